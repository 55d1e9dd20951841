cmake_minimum_required(VERSION 3.10)
project(visp_ibvs_4pts CXX)

set(CMAKE_CXX_STANDARD 11)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(VISP REQUIRED visp_core visp_robot visp_visual_features visp_vs)
include_directories(${VISP_INCLUDE_DIRS})

add_executable(ibvs_4pts ibvs_4pts.cpp)
target_link_libraries(ibvs_4pts ${VISP_LIBRARIES})

# Timing reference for the task update (see README.md, "task_timing").
add_executable(task_timing task_timing.cpp)
target_link_libraries(task_timing ${VISP_LIBRARIES})
# -O2 for this target whatever CMake's Release default (-O3); GCC takes the last -O.
target_compile_options(task_timing PRIVATE -O2)
string(TOUPPER "${CMAKE_BUILD_TYPE}" TT_CONFIG)
target_compile_definitions(task_timing PRIVATE
  TT_BUILD_TYPE=${CMAKE_BUILD_TYPE}
  "TT_CXX_FLAGS=${CMAKE_CXX_FLAGS} ${CMAKE_CXX_FLAGS_${TT_CONFIG}} -O2")
