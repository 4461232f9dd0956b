# C++ examples of the gridcore C ABI. Configure against a gridcore package (gridffi/package.sh):
#   cmake -S cpp_examples -B build -DCMAKE_PREFIX_PATH=$PWD/target/gridcore-pkg && cmake --build build
# The PCL example needs libpcl-dev, the ROS 1 node Debian's ROS packages (see the README);
# each is skipped with a message when its dependency is missing.
cmake_minimum_required(VERSION 3.16)
project(gridcore_examples LANGUAGES C CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(gridcore 0.2 CONFIG REQUIRED)
option(GRIDCORE_EXAMPLES_SANITIZE "Build with AddressSanitizer and UBSan" OFF)
set(strict_warnings -Wall -Wextra -Wpedantic -Werror)

function(gridcore_example name source)
  add_executable(${name} ${source})
  target_compile_options(${name} PRIVATE ${strict_warnings})
  target_link_libraries(${name} PRIVATE gridcore::gridcore)
  if(GRIDCORE_EXAMPLES_SANITIZE)
    target_compile_options(${name} PRIVATE -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
    target_link_options(${name} PRIVATE -fsanitize=address,undefined)
  endif()
endfunction()

gridcore_example(minimal minimal.cpp)
gridcore_example(bad_input bad_input.cpp)
gridcore_example(cloud_check_test cloud_check_test.cpp)
# The plain program that exact mode's speed is compared with: gridcore's header only.
gridcore_example(plain_exact plain_exact.cpp)
# The segmenter example needs a package built with GRIDCORE_FEATURES=infer.
if(gridcore_INFER)
  gridcore_example(segment segment.cpp)
else()
  message(STATUS "gridcore package without the segmenter: skipping segment (GRIDCORE_FEATURES=infer gridffi/package.sh)")
endif()

# The same minimal example against the shared library (in the plain build: a sanitized
# libgridcore.so needs a sanitized program to load it).
if(NOT GRIDCORE_EXAMPLES_SANITIZE)
  add_executable(minimal_shared minimal.cpp)
  target_compile_options(minimal_shared PRIVATE ${strict_warnings})
  target_link_libraries(minimal_shared PRIVATE gridcore::shared)
endif()

find_package(PCL 1.10 QUIET COMPONENTS common io)
if(PCL_FOUND)
  gridcore_example(pcl_example pcl.cpp)
  # PCL's and Eigen's headers are not -Wpedantic clean: include them as system headers.
  target_include_directories(pcl_example SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
  target_link_libraries(pcl_example PRIVATE ${PCL_LIBRARIES})
else()
  message(STATUS "PCL not found: skipping pcl_example (apt-get install libpcl-dev)")
endif()

# Debian's ROS CMake modules run Python with Debian's catkin_pkg: use the system interpreter
# even when another python3 (pyenv, conda) comes first on PATH.
if(NOT PYTHON_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(PYTHON_EXECUTABLE /usr/bin/python3)
endif()
find_package(roscpp QUIET)
find_package(sensor_msgs QUIET)
find_package(nav_msgs QUIET)
find_package(std_msgs QUIET)
if(roscpp_FOUND AND sensor_msgs_FOUND AND nav_msgs_FOUND AND std_msgs_FOUND AND NOT GRIDCORE_EXAMPLES_SANITIZE)
  add_executable(ros1_node ros1_node.cpp)
  target_compile_options(ros1_node PRIVATE ${strict_warnings})
  target_include_directories(ros1_node SYSTEM PRIVATE ${roscpp_INCLUDE_DIRS} ${sensor_msgs_INCLUDE_DIRS}
                                                     ${nav_msgs_INCLUDE_DIRS} ${std_msgs_INCLUDE_DIRS})
  target_link_libraries(ros1_node PRIVATE gridcore::gridcore ${roscpp_LIBRARIES})
  # A package layout roslaunch can resolve: BUILD/ros/gridcore_ros/{package.xml, launch, node}.
  set(ros_pkg ${CMAKE_BINARY_DIR}/ros/gridcore_ros)
  set_target_properties(ros1_node PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${ros_pkg})
  configure_file(ros/package.xml ${ros_pkg}/package.xml COPYONLY)
  configure_file(ros/gridcore_node.launch ${ros_pkg}/launch/gridcore_node.launch COPYONLY)
elseif(NOT GRIDCORE_EXAMPLES_SANITIZE)
  message(STATUS "ROS 1 not found: skipping ros1_node (apt-get install ros-core-dev libnav-msgs-dev)")
endif()
