"""Real depth data in, standard formats out.

- :mod:`runtime.formats.importing`: the common core of ``runtime import``
  (staging folder, pairing of frames by timestamp, ``depth-rig/1`` output);
- :mod:`runtime.formats.rosbag`: ROS 1 / ROS 2 bags and Intel RealSense bags;
- :mod:`runtime.formats.tum`: TUM RGB-D style folders;
- :mod:`runtime.formats.calibration`: OpenCV YAML and OpenPTrack ``camera_poses.yaml``;
- :mod:`runtime.formats.floor`: ``runtime calibrate-floor``;
- :mod:`runtime.formats.export`: skeletons to BVH and CSV;
- :mod:`runtime.formats.rerun_log`: ``runtime track --rerun``.
"""
