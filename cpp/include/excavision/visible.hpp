// Visible pixels of the fitted bodies (issues 4 and 6): each detection's catalog body rendered
// back into the range image, cut by the soil around its segment and by nearer surfaces.
//
// Height above the soil cannot tell the last few millimetres of a partly buried shell from the
// soil: the range noise is as large. The fitted body can: a pixel belongs to the object where
// the body's surface is nearer to the camera than the soil on that ray (the soil hides the rest)
// and no observed surface stands clearly in front of it. This is what a robot needs from the
// labels (which pixels are the object), and it is what the simulator's visible mask is.
#pragma once
#include <vector>

#include <opencv2/core.hpp>

#include "excavision/body_of_revolution.hpp"
#include "excavision/camera.hpp"
#include "excavision/types.hpp"

namespace excavision {

struct VisibleLabels {
  cv::Mat labels;          ///< CV_32SC1: k = detection k-1's visible pixels, 0 = none
  cv::Mat model_depth_mm;  ///< CV_32FC1 z-depth of the nearest rendered body, NaN where none
  /// Per detection: the soil around its segment as 1/z = a (u - cx) + b (v - cy) + c (a plane in
  /// the camera frame); all zero when too few soil pixels surround the segment (then the soil
  /// does not cut the body and the observed range does: a pixel is visible where it is within
  /// the occlusion tolerance of the body).
  std::vector<cv::Vec3d> soil_plane;
};

/// Render every detection's body (catalog entry of its obj_id, pose_m2c) into the image of
/// `camera`; a pixel is detection k's when its body is the nearest rendered one there, lies in
/// front of the soil plane fitted to the valid unlabelled pixels 5-25 px around segment
/// `segment_label` (segments: the labels the detections were fitted to), and the observed depth
/// is not nearer than the body by more than max(3 mm, 4 x the detection's RMS residual) (an
/// occluder). Invalid (NaN) depth pixels are kept when the rest says visible: a sensor's
/// dropouts on the object are the object's. Throws InvalidInput on size mismatches or a
/// detection whose obj_id is not in the catalog.
VisibleLabels visible_labels(const cv::Mat& depth_mm, const Camera& camera, const cv::Mat& segments,
                             const std::vector<Detection>& detections, const std::vector<BodyOfRevolution>& catalog);

}  // namespace excavision
