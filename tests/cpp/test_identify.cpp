// The C++ identify entry point (segment + identify_segments) on an exact render, with and
// without an ROI: the ROI's outside is unmeasured, so a shell outside it is not reported.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "excavision/errors.hpp"
#include "excavision/identify.hpp"
#include "excavision/render.hpp"

using namespace excavision;

namespace {

HeightField flat_soil() {
  cv::Mat z(41, 61, CV_64FC1, cv::Scalar(0.0));
  return HeightField(z, -600, -400, 20);
}

struct Shot {
  cv::Mat depth;
  cv::Rect box;  // the shell's visible pixels
  Eigen::Vector3d centre;
};

// A 75 mm shell lying along world x, its axis 10 mm below the soil (about 63 % of its
// diameter shows), centred at world (cx, cy).
Shot shell_on_soil(double cx, double cy) {
  const auto catalog = builtin_catalog();
  const BodyOfRevolution& m = catalog.front();
  RenderScene scene;
  scene.soil = flat_soil();
  const Eigen::Vector3d centre(cx, cy, -10.0);
  const Eigen::Vector3d axis(1, 0, 0);
  scene.bodies.push_back({m, Pose::from_axis(centre - 0.5 * m.length_mm() * axis, axis)});
  const RenderOutput out = render(Camera::paper_rig(), scene);
  cv::Mat mask = out.labels == 1;
  return {out.depth_mm, cv::boundingRect(mask), centre};
}

}  // namespace

TEST(Identify, RoiKeepsOrExcludesAShell) {
  const Camera cam = Camera::paper_rig();
  const auto catalog = builtin_catalog();
  const Shot s = shell_on_soil(150, 0);
  ASSERT_GT(s.box.area(), 1000);

  const IdentifyResult whole = identify(s.depth, cam, catalog);
  ASSERT_EQ(whole.detections.size(), 1u);
  EXPECT_EQ(whole.detections[0].obj_id, catalog.front().id);
  EXPECT_LT((whole.detections[0].position_mm - s.centre).norm(), 3.0);

  // An ROI around the shell (60 px margin): the same shell, to within 1 mm.
  const cv::Rect around = (s.box + cv::Size(120, 120)) - cv::Point(60, 60);
  const IdentifyResult kept = identify(s.depth, cam, catalog, Config(), Roi::from_rectangle(around.x, around.y,
                                                                                             around.width, around.height));
  ASSERT_EQ(kept.detections.size(), 1u);
  EXPECT_LT((kept.detections[0].position_mm - whole.detections[0].position_mm).norm(), 1.0);

  // An ROI (polygon) on the other side of the image, clear of the shell: nothing there.
  ASSERT_GT(s.box.x, 200);
  const int right = s.box.x - 40;
  const Roi left = Roi::from_polygon({{0, 0}, {right, 0}, {right, cam.height - 1}, {0, cam.height - 1}});
  const IdentifyResult none = identify(s.depth, cam, catalog, Config(), left);
  EXPECT_TRUE(none.detections.empty());
  // The input depth itself is untouched (the ROI works on a copy).
  EXPECT_TRUE(std::isfinite(s.depth.at<float>(s.box.y + s.box.height / 2, s.box.x + s.box.width / 2)));
}

TEST(Identify, RoiOutsideTheImageIsATypedError) {
  const Camera cam = Camera::paper_rig();
  const Shot s = shell_on_soil(150, 0);
  EXPECT_THROW(identify(s.depth, cam, builtin_catalog(), Config(), Roi::from_rectangle(cam.width + 10, 0, 50, 50)),
               InvalidInput);
}
