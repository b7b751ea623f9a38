# Progress of klsac_ros trainer_node on /klsac/trainer/progress, published after every
# processing round (lock-step training: after every transition). QoS: reliable,
# transient_local, depth 10 (klsac_ros.training.qos.PROGRESS_QOS). A lock-step acting node
# waits until its last transition is listed as processed before its next control step.

std_msgs/Header header

string run_id              # same as PolicyWeights.run_id
string phase               # warmup | training
uint64 transitions         # transitions processed (stored, and the updates they call for done)
uint32 version             # current PolicyWeights.version
bool explore_uniform       # current PolicyWeights.explore_uniform
uint64 critic_updates
uint64 actor_updates
string[] worker_ids
uint64[] worker_next_seq   # per worker: every seq below this one has been processed
