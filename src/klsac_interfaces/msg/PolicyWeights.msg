# The actor's weights, published by klsac_ros trainer_node on /klsac/policy/weights
# whenever they change. QoS: reliable, transient_local, keep-last depth 1
# (klsac_ros.training.qos.WEIGHTS_QOS), so a late-joining acting node gets the latest.
# Acting nodes swap to a new version between two control steps.

std_msgs/Header header

string run_id           # identity of the training run (checkpoint dir + creation time)
uint32 version          # increases with every actor update (0 = the initial weights)
string format           # encoding of data: "klsac_core.ActorPolicy.state_bytes"
uint8[] data            # klsac_core ActorPolicy.state_bytes()
uint64 transitions      # transitions in the replay buffer's history when produced
uint64 critic_updates   # LS2BR critic solves so far (Eq. (19))
uint64 actor_updates    # actor gradient steps so far (Eq. (22))
bool explore_uniform    # warm-up with klsac agent.warmup_policy "uniform": act uniformly at random
