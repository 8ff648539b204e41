# A robot controller's view of excavision: a separate project that finds the installed library.
#   cmake -S examples/controller -B /tmp/c -DCMAKE_PREFIX_PATH=<install prefix> && cmake --build /tmp/c
cmake_minimum_required(VERSION 3.22)
project(excavision_controller LANGUAGES CXX)

find_package(excavision 0.1 CONFIG REQUIRED)

add_executable(excavision_controller main.cpp)
target_link_libraries(excavision_controller PRIVATE excavision::excavision)
