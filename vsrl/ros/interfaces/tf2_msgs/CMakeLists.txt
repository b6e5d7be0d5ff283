# tf2_msgs/TFMessage only: the message type of /tf, which vsrl's sim publishes. The package index
# has no tf2_msgs wheel, so `python -m vsrl.ros build-interfaces` builds this package with the ROS
# build tools that are on the index and installs it into the Python environment's prefix.
cmake_minimum_required(VERSION 3.16)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

# The message wheels' exported CMake targets carry include folders of the machine that built
# them (its Python's headers, e.g. under /opt/python/); CMake refuses an imported target whose
# include folder is missing. Keep only the folders that exist here (and generator expressions).
function(vsrl_keep_existing_include_dirs)
  get_property(targets DIRECTORY PROPERTY IMPORTED_TARGETS)
  foreach(target IN LISTS targets)
    get_target_property(folders ${target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT folders)
      continue()
    endif()
    set(existing "")
    foreach(folder IN LISTS folders)
      if(folder MATCHES "^\\$<" OR EXISTS "${folder}")
        list(APPEND existing "${folder}")
      endif()
    endforeach()
    set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${existing}")
  endforeach()
endfunction()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs)

vsrl_keep_existing_include_dirs()

ament_package()
