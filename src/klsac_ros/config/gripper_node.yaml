# Parameters of `klsac_ros gripper_node` (closes/opens the gripper through the UR driver's
# /io_and_status_controller/set_io by the simulator's grasp/release rule).
# Documented in src/klsac_ros/klsac_ros/gripper_node.py (GRIPPER_PARAMETERS).
# grasp_radius and success_tolerance are not set here: they come from the EnvConfig
# (env_config, '' = the defaults of src/ur5_sim_bridge/config/ur5_env.yaml), as in the env.
/**:
  ros__parameters:
    env_config: ""
    # the gripper output, in ur_msgs/srv/SetIO numbers: FUN_SET_DIGITAL_OUT (1) on
    # PIN_TOOL_DOUT0 (16, tool connector digital output 0); high closes, low opens.
    # Another wiring: PIN_TOOL_DOUT1 = 17, PIN_DOUT0..7 = 0..7, PIN_CONF_OUT0..7 = 8..15;
    # an inverted gripper input: gripper_close_state 0.0.
    gripper_io_fun: 1
    gripper_io_pin: 16
    gripper_close_state: 1.0
    input_timeout: 0.5        # joint states older than this [s]: no decision
    object_hold: 10.0         # decide on a cube pose up to this old (the grip hides the marker)
    target_timeout: 1.0       # open only on a target up to this old [s]
    slip_distance: 0.05       # cube seen this far from the grip after closing: grasp lost [m]
    stamp_tolerance: 0.05     # ... compared with the joint state stamped within this of the pose [s]
    call_rate: 5.0            # set_io calls per second at most
    call_timeout: 2.0
    retry_period: 0.5
    open_on_start: true       # command open once at start
    dry_run: false
    # set_io only while the driver's robot_program_running is true (as policy_node commands);
    # no message yet = not running. false: bag replays, a bench without the driver
    require_program_running: true
    log_throttle: 5.0
