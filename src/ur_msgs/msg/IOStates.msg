# Every I/O of the controller at one instant (the driver's io_and_status_controller
# publishes it on ~/io_states). Tool outputs are digital_out_states pins 16 and 17.
Digital[] digital_in_states
Digital[] digital_out_states
Digital[] flag_states
Analog[] analog_in_states
Analog[] analog_out_states
