cmake_minimum_required(VERSION 3.10)
project(hdif)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
add_compile_options(-Wall -Wextra)

set(HDIF_CATKIN_COMPONENTS
  roscpp rospy nodelet pluginlib std_msgs geometry_msgs sensor_msgs nav_msgs visualization_msgs
  diagnostic_msgs diagnostic_updater tf2 tf2_ros tf2_geometry_msgs dynamic_reconfigure
  cv_bridge tf2_eigen actionlib move_base_msgs)
find_package(catkin REQUIRED COMPONENTS ${HDIF_CATKIN_COMPONENTS} message_generation)
find_package(Eigen3 REQUIRED)
find_package(Threads REQUIRED)

catkin_python_setup()

add_message_files(FILES
  GridMapInfo.msg
  GridMap.msg
  AckermannDrive.msg
  AckermannDriveStamped.msg
  TraversabilityCost.msg
  ModelVersion.msg
)
generate_messages(DEPENDENCIES std_msgs geometry_msgs)

# dynamic_reconfigure parameter sets (cfg/*.cfg), if any.
file(GLOB HDIF_CFG_FILES RELATIVE ${PROJECT_SOURCE_DIR} cfg/*.cfg)
if(HDIF_CFG_FILES)
  generate_dynamic_reconfigure_options(${HDIF_CFG_FILES})
endif()

catkin_package(
  INCLUDE_DIRS include
  LIBRARIES hdif_core hdif_nodelets
  CATKIN_DEPENDS message_runtime roscpp nodelet std_msgs geometry_msgs sensor_msgs nav_msgs
                 visualization_msgs diagnostic_msgs actionlib move_base_msgs
  DEPENDS EIGEN3
)

include_directories(include ${EIGEN3_INCLUDE_DIRS})

# --- ROS-free C++ core (Eigen only) ------------------------------------------------------------
file(GLOB HDIF_CORE_SOURCES CONFIGURE_DEPENDS src/core/*.cpp)
add_library(hdif_core ${HDIF_CORE_SOURCES})
target_include_directories(hdif_core PUBLIC include ${EIGEN3_INCLUDE_DIRS})
target_link_libraries(hdif_core PUBLIC Threads::Threads)

# --- roscpp glue: nodelets and message conversions -------------------------------------------------
file(GLOB HDIF_NODELET_SOURCES CONFIGURE_DEPENDS src/nodelets/*.cpp)
add_library(hdif_nodelets ${HDIF_NODELET_SOURCES})
target_include_directories(hdif_nodelets PUBLIC ${catkin_INCLUDE_DIRS})
target_link_libraries(hdif_nodelets hdif_core ${catkin_LIBRARIES})
add_dependencies(hdif_nodelets ${PROJECT_NAME}_generate_messages_cpp ${catkin_EXPORTED_TARGETS})
if(HDIF_CFG_FILES)
  add_dependencies(hdif_nodelets ${PROJECT_NAME}_gencfg)
endif()

# --- benchmarks (bench/*.cpp, one executable each; not installed) ---------------------------------
file(GLOB HDIF_BENCH_SOURCES CONFIGURE_DEPENDS bench/*.cpp)
foreach(src ${HDIF_BENCH_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} hdif_core)
endforeach()

# --- Python executables -------------------------------------------------------------------------
file(GLOB HDIF_SCRIPTS CONFIGURE_DEPENDS scripts/*)
if(HDIF_SCRIPTS)
  catkin_install_python(PROGRAMS ${HDIF_SCRIPTS} DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
endif()
# rostest helper nodes run through catkin's relays too, so they use the venv interpreter.
file(GLOB HDIF_TEST_NODES CONFIGURE_DEPENDS test/rostest/*.py)
if(HDIF_TEST_NODES)
  catkin_install_python(PROGRAMS ${HDIF_TEST_NODES} DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION})
endif()

# --- install ------------------------------------------------------------------------------------
install(TARGETS hdif_core hdif_nodelets
  ARCHIVE DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  LIBRARY DESTINATION ${CATKIN_PACKAGE_LIB_DESTINATION}
  RUNTIME DESTINATION ${CATKIN_GLOBAL_BIN_DESTINATION})
install(DIRECTORY include/hdif/ DESTINATION ${CATKIN_PACKAGE_INCLUDE_DESTINATION})
install(FILES nodelet_plugins.xml DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})
install(DIRECTORY launch config models DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION})

# --- tests --------------------------------------------------------------------------------------
if(CATKIN_ENABLE_TESTING)
  find_package(rostest REQUIRED)
  # Test files carry no main(): link googletest's.
  if(TARGET gtest_main)
    set(HDIF_GTEST_MAIN gtest_main)
  else()
    find_package(GTest REQUIRED)
    set(HDIF_GTEST_MAIN GTest::Main)
  endif()
  # Every test/gtest/test_*.cpp is one gtest executable; ros_test_* ones also get roscpp.
  file(GLOB HDIF_GTESTS CONFIGURE_DEPENDS test/gtest/test_*.cpp)
  foreach(src ${HDIF_GTESTS})
    get_filename_component(name ${src} NAME_WE)
    catkin_add_gtest(${name} ${src})
    target_link_libraries(${name} hdif_core ${HDIF_GTEST_MAIN})
  endforeach()
  file(GLOB HDIF_ROS_GTESTS CONFIGURE_DEPENDS test/gtest/ros_test_*.cpp)
  foreach(src ${HDIF_ROS_GTESTS})
    get_filename_component(name ${src} NAME_WE)
    catkin_add_gtest(${name} ${src})
    target_link_libraries(${name} hdif_nodelets ${catkin_LIBRARIES} ${HDIF_GTEST_MAIN})
    add_dependencies(${name} ${PROJECT_NAME}_generate_messages_cpp)
  endforeach()
  file(GLOB HDIF_ROSTESTS CONFIGURE_DEPENDS test/rostest/*.test)
  foreach(t ${HDIF_ROSTESTS})
    add_rostest(${t})
  endforeach()
endif()
