# Parameters of `ur5_sim_bridge sim_node` (the simulated UR5 + RG2 + D435i).
# Documented in src/ur5_sim_bridge/ur5_sim_bridge/sim_node.py (SIM_PARAMETERS).
/**:
  ros__parameters:
    env_config: ""            # EnvConfig YAML of ur5_sim_bridge ("" = defaults)
    obstacles: false          # true: obstacle task (21-D state)
    randomization: ""         # domain randomisation: "" (off), cell, or a YAML file (sim_node.py docstring)
    seed: 0                   # seed of the start-up episode
    lockstep: true            # one control step per command; false: real time
    control_rate: 0.0         # real time [Hz] (0: 1 / env control period = 24 Hz)
    republish_period: 0.5     # lock-step: re-send the idle state this often [s]
    publish_clock: true
    publish_camera: true
    camera_period: 0.2        # real time: camera frame period [s]
    camera_every: 1           # lock-step: camera frame every n steps
    camera_width: 0           # 0: env config (640x480, like the D435i colour stream)
    camera_height: 0
    end_episodes: true        # ignore commands after terminated/truncated until a reset
    auto_reset: false
    log_throttle: 5.0
    gripper_mode: auto        # auto: the env closes/opens the gripper itself; io: only set_io does
    gripper_io_fun: 1         # SetIO FUN_SET_DIGITAL_OUT (3: FUN_SET_ANALOG_OUT)
    gripper_io_pin: 16        # SetIO PIN_TOOL_DOUT0 (tool connector digital output 0)
    gripper_close_state: 1.0  # the output state that closes the gripper (others open it)
    publish_tf: true          # /tf (links, cube, target) and /tf_static (fixed joints, camera)
    mesh_uri: file            # /robot_description meshes: file:// (this machine) or package://example-robot-data
    camera_frame_prefix: camera   # camera_link, camera_color_frame, camera_color_optical_frame ('' = none)
    cube_frame: klsac_sim_cube    # ground-truth cube frame ('' = none)
    target_frame: klsac_target    # task target frame ('' = none)
