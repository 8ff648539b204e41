# C++ benchmarks against PCL baselines (built with -DEXCAVISION_BUILD_BENCH=ON; not tests).
find_package(PCL 1.13 REQUIRED COMPONENTS common search kdtree features sample_consensus segmentation)
add_executable(bench_cylinder bench_cylinder.cpp)
target_link_libraries(bench_cylinder PRIVATE excavision::excavision ${PCL_LIBRARIES})
target_include_directories(bench_cylinder SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(bench_cylinder PRIVATE ${PCL_DEFINITIONS})
# identify_segments on a stored image (bench/bench_identify.py --dump DIR writes it): CPU time, profiling.
add_executable(bench_identify bench_identify.cpp)
target_link_libraries(bench_identify PRIVATE excavision::excavision)
# Axis + matching per object vs PCL normals + SACSegmentationFromNormals on the same segment points
# (the --dump directories of bench/bench_identify.py).
add_executable(bench_axis_pcl bench_axis_pcl.cpp)
target_link_libraries(bench_axis_pcl PRIVATE excavision::excavision ${PCL_LIBRARIES})
target_include_directories(bench_axis_pcl SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(bench_axis_pcl PRIVATE ${PCL_DEFINITIONS})
# ev.segment on a stored raw float32 depth: CPU time per call, and the driver for callgrind.
add_executable(bench_segment bench_segment.cpp)
target_link_libraries(bench_segment PRIVATE excavision::excavision)
