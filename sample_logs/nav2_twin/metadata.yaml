rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 30001000000
  files:
  - duration:
      nanoseconds: 30001000000
    message_count: 302
    path: nav2_twin.mcap
    starting_time:
      nanoseconds_since_epoch: 1699999999999000000
  message_count: 302
  relative_file_paths:
  - nav2_twin.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1699999999999000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 301
    topic_metadata:
      name: /odom
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 1
    topic_metadata:
      name: /plan
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Path
      type_description_hash: 
        RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b
  version: 9
