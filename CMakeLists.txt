cmake_minimum_required(VERSION 3.22)
# C is enabled as well as CXX: PCL's CMake config goes through VTK's, which needs MPI::MPI_C.
project(excavision VERSION 0.1.0 LANGUAGES C CXX)

# ------------------------------------------------------------------ Options
option(EXCAVISION_BUILD_PYTHON "Build the pybind11 module excavision._core" OFF)
option(EXCAVISION_BUILD_TESTS "Build the gtest suites" ON)
option(EXCAVISION_BUILD_EXAMPLES "Build examples/controller in-tree" OFF)
option(EXCAVISION_BUILD_BENCH "Build the C++ benchmarks in bench/cpp (PCL baselines)" OFF)
if(SKBUILD)
  # Under scikit-build-core: the wheel holds only the Python package and its extension.
  set(EXCAVISION_BUILD_PYTHON ON)
  set(EXCAVISION_BUILD_TESTS OFF)
endif()
# The Python extension links a static PIC core (no "shared core not found at import");
# the installed C++ library is shared, which keeps PCL a private dependency for controllers.
if(EXCAVISION_BUILD_PYTHON AND NOT DEFINED EXCAVISION_SHARED)
  set(EXCAVISION_SHARED OFF)
endif()
option(EXCAVISION_SHARED "Build the core as a shared library" ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

# ------------------------------------------------------------------ Dependencies
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenCV 4.6 REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
find_package(PCL 1.13 REQUIRED COMPONENTS common io)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(ZLIB REQUIRED)  # PNG data validated before OpenCV decodes it (libpng prints on errors)
find_package(OpenMP)

# ------------------------------------------------------------------ Build
file(GLOB EXCAVISION_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cpp/src/*.cpp)
if(EXCAVISION_SHARED)
  add_library(excavision SHARED ${EXCAVISION_SOURCES})
else()
  add_library(excavision STATIC ${EXCAVISION_SOURCES})
endif()
add_library(excavision::excavision ALIAS excavision)
set_target_properties(excavision PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR})
target_compile_features(excavision PUBLIC cxx_std_17)
target_include_directories(excavision PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/cpp/include>
  $<INSTALL_INTERFACE:include>)
target_compile_definitions(excavision PUBLIC EXCAVISION_VERSION="${PROJECT_VERSION}")
# Public: Eigen and OpenCV types appear in the headers. Private: PCL (PCD reading) and JSON.
target_link_libraries(excavision
  PUBLIC Eigen3::Eigen ${OpenCV_LIBS}
  PRIVATE ${PCL_LIBRARIES} nlohmann_json::nlohmann_json ZLIB::ZLIB)
target_include_directories(excavision SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_include_directories(excavision SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(excavision PRIVATE ${PCL_DEFINITIONS})
if(OpenMP_CXX_FOUND)
  target_link_libraries(excavision PRIVATE OpenMP::OpenMP_CXX)
endif()
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(excavision PRIVATE -Wall -Wextra -Wno-unused-parameter)
  if(EXCAVISION_SHARED)
    target_link_options(excavision PRIVATE -Wl,--no-undefined)  # catch missing symbols at link time
  endif()
endif()

if(EXCAVISION_BUILD_PYTHON)
  find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 2.10 CONFIG REQUIRED)
  file(GLOB EXCAVISION_BINDINGS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/python/bindings/*.cpp)
  pybind11_add_module(_core MODULE ${EXCAVISION_BINDINGS})
  target_link_libraries(_core PRIVATE excavision::excavision)
  target_compile_definitions(_core PRIVATE EXCAVISION_VERSION_INFO="${PROJECT_VERSION}")
  install(TARGETS _core LIBRARY DESTINATION excavision COMPONENT python)
endif()

# ------------------------------------------------------------------ Test
if(EXCAVISION_BUILD_TESTS)
  enable_testing()
  find_package(GTest 1.11 REQUIRED)
  include(GoogleTest)
  file(GLOB EXCAVISION_CPP_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/cpp/test_*.cpp)
  foreach(test_src ${EXCAVISION_CPP_TESTS})
    get_filename_component(test_name ${test_src} NAME_WE)
    add_executable(${test_name} ${test_src})
    target_link_libraries(${test_name} PRIVATE excavision::excavision GTest::gtest_main)
    target_compile_definitions(${test_name} PRIVATE
      EXCAVISION_SHARED_DATA="${CMAKE_CURRENT_SOURCE_DIR}/../shared/data")
    gtest_discover_tests(${test_name} DISCOVERY_TIMEOUT 60)
  endforeach()
endif()

if(EXCAVISION_BUILD_BENCH)
  add_subdirectory(bench/cpp)
endif()

if(EXCAVISION_BUILD_EXAMPLES)
  add_subdirectory(examples/controller)
endif()

# ------------------------------------------------------------------ Install
if(NOT SKBUILD)
  include(GNUInstallDirs)
  include(CMakePackageConfigHelpers)
  install(TARGETS excavision EXPORT excavisionTargets
    LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT cpp
    ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT cpp
    RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT cpp)
  install(DIRECTORY cpp/include/excavision DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} COMPONENT cpp)
  install(EXPORT excavisionTargets NAMESPACE excavision::
    DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/excavision COMPONENT cpp)
  configure_package_config_file(cmake/excavisionConfig.cmake.in
    ${CMAKE_CURRENT_BINARY_DIR}/excavisionConfig.cmake
    INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/excavision)
  write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/excavisionConfigVersion.cmake
    COMPATIBILITY SameMinorVersion)
  install(FILES ${CMAKE_CURRENT_BINARY_DIR}/excavisionConfig.cmake
                ${CMAKE_CURRENT_BINARY_DIR}/excavisionConfigVersion.cmake
    DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/excavision COMPONENT cpp)
endif()
