<?xml version="1.0" encoding="UTF-8"?>
<policy version="0.2.0">
  <enclaves>
    <enclave path="/klsac/gripper_node">
      <profiles>
        <profile ns="/" node="gripper_node">
          <topics subscribe="ALLOW">
            <topic>io_and_status_controller/robot_program_running</topic>
            <topic>joint_states</topic>
            <topic>klsac/object_pose</topic>
            <topic>klsac/task/target_pose</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>diagnostics</topic>
            <topic>parameter_events</topic>
            <topic>rosout</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
          <services request="ALLOW">
            <service>io_and_status_controller/set_io</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/klsac/object_localizer">
      <profiles>
        <profile ns="/" node="object_localizer">
          <topics subscribe="ALLOW">
            <topic>camera/camera/aligned_depth_to_color/image_raw</topic>
            <topic>camera/camera/color/camera_info</topic>
            <topic>camera/camera/color/image_raw</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>diagnostics</topic>
            <topic>klsac/object_marker</topic>
            <topic>klsac/object_pose</topic>
            <topic>parameter_events</topic>
            <topic>rosout</topic>
            <topic>tf</topic>
            <topic>tf_static</topic>
            <topic>~/camera_pose</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/recalibrate</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/klsac/policy_node">
      <profiles>
        <profile ns="/" node="policy_node">
          <topics subscribe="ALLOW">
            <topic>io_and_status_controller/io_states</topic>
            <topic>io_and_status_controller/robot_program_running</topic>
            <topic>joint_states</topic>
            <topic>klsac/object_pose</topic>
            <topic>klsac/task/target_pose</topic>
            <topic>speed_scaling_state_broadcaster/speed_scaling</topic>
          </topics>
          <topics publish="ALLOW">
            <topic>diagnostics</topic>
            <topic>klsac/policy/command</topic>
            <topic>parameter_events</topic>
            <topic>rosout</topic>
            <topic>scaled_joint_trajectory_controller/joint_trajectory</topic>
            <topic>~/transition_event</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/arm</service>
            <service>~/change_state</service>
            <service>~/describe_parameters</service>
            <service>~/get_available_states</service>
            <service>~/get_available_transitions</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_state</service>
            <service>~/get_transition_graph</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/klsac/target_node">
      <profiles>
        <profile ns="/" node="target_node">
          <topics publish="ALLOW">
            <topic>klsac/task/target_pose</topic>
            <topic>parameter_events</topic>
            <topic>rosout</topic>
          </topics>
          <services reply="ALLOW">
            <service>~/describe_parameters</service>
            <service>~/get_parameter_types</service>
            <service>~/get_parameters</service>
            <service>~/get_type_description</service>
            <service>~/list_parameters</service>
            <service>~/next</service>
            <service>~/set_parameters</service>
            <service>~/set_parameters_atomically</service>
          </services>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
