// The PCL peer of the cylinder benchmarks: normals (30 nearest neighbours, kd-tree) then
// SACSegmentationFromNormals, cylinder model, RANSAC, 10,000 iterations, 1.5 mm inlier threshold,
// normal distance weight 0.1, radius limited to [r_lo, r_hi]. Coefficients: point (3), axis (3),
// radius; fewer than 7 values when it found none.
#pragma once

#include <pcl/ModelCoefficients.h>
#include <pcl/features/normal_3d.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/search/kdtree.h>
#include <pcl/segmentation/sac_segmentation.h>

inline pcl::ModelCoefficients pcl_cylinder(const pcl::PointCloud<pcl::PointXYZ>::Ptr& cloud, double r_lo, double r_hi) {
  pcl::NormalEstimation<pcl::PointXYZ, pcl::Normal> ne;
  pcl::search::KdTree<pcl::PointXYZ>::Ptr tree(new pcl::search::KdTree<pcl::PointXYZ>);
  pcl::PointCloud<pcl::Normal>::Ptr normals(new pcl::PointCloud<pcl::Normal>);
  ne.setSearchMethod(tree);
  ne.setInputCloud(cloud);
  ne.setKSearch(30);
  ne.compute(*normals);
  pcl::SACSegmentationFromNormals<pcl::PointXYZ, pcl::Normal> seg;
  seg.setOptimizeCoefficients(true);
  seg.setModelType(pcl::SACMODEL_CYLINDER);
  seg.setMethodType(pcl::SAC_RANSAC);
  seg.setNormalDistanceWeight(0.1);
  seg.setMaxIterations(10000);
  seg.setDistanceThreshold(1.5);
  seg.setRadiusLimits(r_lo, r_hi);
  seg.setInputCloud(cloud);
  seg.setInputNormals(normals);
  pcl::PointIndices inl;
  pcl::ModelCoefficients coef;
  seg.segment(inl, coef);
  return coef;
}
