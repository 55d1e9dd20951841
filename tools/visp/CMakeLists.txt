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
