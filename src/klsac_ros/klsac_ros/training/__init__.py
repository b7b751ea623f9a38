"""Training over topics: the pure parts of ``klsac_ros trainer_node`` and of the acting side.

* :mod:`.qos` -- topic names and QoS profiles of the training graph;
* :mod:`.conversions` -- ``Transition`` / ``PolicyWeights`` / ``TrainerProgress`` <-> numpy;
* :mod:`.ingest` -- validation and the thread-safe ingestion queue (with per-worker
  sequence tracking and episode statistics);
* :mod:`.config` -- ``TrainerConfig`` (the ``trainer:`` section of ``config/trainer.yaml``);
* :mod:`.loop` -- the trainer thread that runs Algorithm 2 on its own schedule;
* :mod:`.resume` -- periodic atomic checkpoints of agent + replay buffer + trainer state.

Nothing here creates a node; everything is tested without a running graph.
"""
