# One decision of the KLSAC policy node (published on /klsac/policy/command).
# The header stamp is the stamp of the /joint_states message that triggered it, so a
# consumer can pair the command with the state it answers.

std_msgs/Header header

string[] name           # UR joint names, in the order of the arrays below
float64[] observation   # paper state vector s = [theta, g, b, y(, o1, o2)] the actor saw
float64[] action        # raw actor output in [-1, 1]
float64[] delta         # joint increments after the safety clamp, rad
float64[] position      # absolute joint targets = reference + delta, rad (reference: the measured
                        # joints, or the previous target with env_config action_reference: setpoint)

bool sent               # true if the targets went to the UR controller topic
string blocked_reason   # why not sent ('' when sent): dry_run, stale:<input>, nan:<input>, ...
float64 latency_ms      # /joint_states receipt -> command publish [ms] (lock-step: includes
                        # waiting for the other inputs of the same stamp, e.g. perception)
float64 compute_ms      # inputs complete -> command publish [ms] (state, actor, clamp, publish)
