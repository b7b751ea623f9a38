"""rosbag2 tools for KLSAC without ``ros2 bag``: record, play, info, repair, policy regression,
offline datasets and offline training (``python -m klsac_ros.bag --help``).

Modules: ``storage`` (MCAP/sqlite3 writer, metadata v9), ``reader`` (rosbags reader with
named errors), ``repair`` (salvage of truncated/unfinalised bags), ``recorder``/``player``
(rclpy nodes), ``dataset``/``rollouts``/``offline`` (offline KLSAC), ``regress``.
"""
