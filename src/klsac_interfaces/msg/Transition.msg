# One environment transition (s_t, a_t, r_t, s_t+1), Algorithm 2 line 9 of the paper.
# Published by an acting node in training mode (klsac_ros policy_node, mode training) on
# the worker's relative topic `klsac/transitions` (e.g. /w0/klsac/transitions), read by
# klsac_ros trainer_node. QoS: reliable, keep-last depth 100000, volatile
# (klsac_ros.training.qos.TRANSITION_QOS). The reward and the end flags are those of the
# task code (ur5_sim_bridge.envs.task) computed by the simulator for that step.

std_msgs/Header header

string worker_id        # acting worker's id (its namespace without '/', e.g. "w0")
uint64 seq              # per-worker transition counter, 0, 1, 2, ... (gaps = lost messages)
uint32 policy_version   # version of the actor weights that chose the action (0 = initial)
uint32 episode          # per-worker episode counter (first episode = 1)
uint32 step             # control step within the episode, 0-based (s_t was observed at t = step)
int64 episode_seed      # seed of the episode's reset (-1: unseeded)
float64[] observation
float64[] action        # raw actor output in [-1, 1] (what the critic evaluates)
float64 reward
float64[] next_observation
bool terminated         # task end (success / collision): no bootstrap
bool truncated          # time limit: bootstrap from next_observation
bool success            # the task's success test after this step (ur5_sim_bridge.envs.task.is_success)
uint64 session          # random id the worker draws at start (0: unknown): seq 0 in a new session is a restart, in the same session a replay
