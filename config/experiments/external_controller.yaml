# The arm without servos, driven by a controller of your own through one command topic: the
# convention of ros2_control's JointStateTopicSystem (docs/design.md §10). Real time, for
# --duration (60 s by default) or Ctrl-C; the recorder keeps the run.
experiment:
  name: external_controller
  kind: free
  description: the arm under an external controller on /joint_commands (real time)
  duration: 60.0
  seed: 1
  nodes: [hardware, recorder]
parameters:
  hardware:
    ros__parameters:
      mode: realtime
      joint_commands_topic: /joint_commands
