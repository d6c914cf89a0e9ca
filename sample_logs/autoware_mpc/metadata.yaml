rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    lattune.driver: Autoware's lateral MPC (lattune's NumPy reference), osqp as 
      shipped
    lattune.plant_dead_time: '0.24'
    lattune.plant_max_steer: '0.7'
    lattune.plant_rate_limit: '5.0'
    lattune.plant_steer_bias: '0.0'
    lattune.plant_tau: '0.27'
    lattune.plant_wheelbase: '2.79'
    lattune.planted_heading_error: '0.1'
    lattune.planted_heading_error_squared_vel: '0.8'
    lattune.planted_lat_error: '0.3'
    lattune.planted_lat_jerk: '0.4'
    lattune.planted_low_curvature_heading_error: '0.0'
    lattune.planted_low_curvature_heading_error_squared_vel: '0.3'
    lattune.planted_low_curvature_lat_error: '0.1'
    lattune.planted_low_curvature_lat_jerk: '0.0'
    lattune.planted_low_curvature_steer_acc: '1e-06'
    lattune.planted_low_curvature_steer_rate: '0.0'
    lattune.planted_low_curvature_steering_input: '1.0'
    lattune.planted_low_curvature_steering_input_squared_vel: '0.25'
    lattune.planted_steer_acc: '1e-06'
    lattune.planted_steer_rate: '0.0'
    lattune.planted_steering_input: '1.0'
    lattune.planted_steering_input_squared_vel: '0.1'
    lattune.planted_terminal_heading_error: '0.1'
    lattune.planted_terminal_lat_error: '1.0'
    lattune.steering_noise_rad: '0.0005'
  duration:
    nanoseconds: 15000000000
  files:
  - duration:
      nanoseconds: 15000000000
    message_count: 1554
    path: autoware_mpc.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
  message_count: 1554
  relative_file_paths:
  - autoware_mpc.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 451
    topic_metadata:
      name: /localization/kinematic_state
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 151
    topic_metadata:
      name: /planning/scenario_planning/trajectory
      offered_qos_profiles: []
      serialization_format: cdr
      type: autoware_planning_msgs/msg/Trajectory
      type_description_hash: 
        RIHS01_8259168af0abd0d3fa8297048f83aae4dad0955bd2d4e0904bcdc4f6f99a61b2
  - message_count: 451
    topic_metadata:
      name: /vehicle/status/steering_status
      offered_qos_profiles: []
      serialization_format: cdr
      type: autoware_vehicle_msgs/msg/SteeringReport
      type_description_hash: 
        RIHS01_aa3acc9ca95ebc4daf9dec0ecf87911ad9c196392857c3026bfead589db65a94
  - message_count: 501
    topic_metadata:
      name: /control/command/control_cmd
      offered_qos_profiles: []
      serialization_format: cdr
      type: autoware_control_msgs/msg/Control
      type_description_hash: 
        RIHS01_7818be59aa790ebb777db06e55a2c15e3756de4cc35c80b1e8271afc5bab2e9d
  version: 9
