"""The simulated world (MuJoCo): five manipulation tasks, a human demonstrator, a parallel-jaw robot gripper
and a realistic stereo RGBD sensor. Entry point: ``motionfield.sim.env.make_task``; recording stages in
``motionfield.sim.record``. Nothing heavy is imported here (the config loader imports ``sim.config``)."""
