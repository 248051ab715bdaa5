cmake_minimum_required(VERSION 3.8)
project(push_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(trajectory_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/PushCommand.msg"
  "msg/PushResult.msg"
  "msg/PlannerStatus.msg"
  "msg/BoxInfo.msg"
  "msg/ModelInfo.msg"
  "srv/PredictPush.srv"
  "srv/ResetBox.srv"
  "srv/ExecuteTrajectory.srv"
  "action/PushBox.action"
  DEPENDENCIES std_msgs builtin_interfaces trajectory_msgs geometry_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
