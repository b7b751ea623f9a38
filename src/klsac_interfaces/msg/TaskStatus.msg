# State of the simulated grasp-and-place task after one control step.
# Published by ur5_sim_bridge/sim_node on /klsac/task/status, once per control step,
# with the same header stamp as the /joint_states message of that step.

std_msgs/Header header

uint32 episode          # episode counter since the node started (first reset = 1)
uint32 step             # control steps taken in this episode (0 right after reset)
int64 seed              # seed of the last reset (-1: not seeded)

bool grasped            # object held by the gripper
bool collision          # arm touched an obstacle or the table this step
bool success            # object placed at the target (the task's success test)
bool terminated         # episode ended by the task (success or collision)
bool truncated          # episode ended by the step limit

float64 reward          # task reward of this step (Eq. (26) / (27) of the paper)
float64 episode_return  # sum of rewards since the reset
float64 gripper_object_distance   # d(b, g), metres
float64 object_target_distance    # d(b, y), metres
