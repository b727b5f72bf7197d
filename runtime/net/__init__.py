"""The camera network of the paper: one node per camera, one master.

A node (:mod:`runtime.net.node`) reads one depth camera (a recording's camera
replayed, or a RealSense device), runs the per-camera stage of the pipeline
(:meth:`runtime.tracker.Tracker.camera_stage`: depth to world cloud, floor,
people detection) and sends each frame's detections to the master. The master
(:mod:`runtime.net.master`) pairs the cameras' frames by timestamp
(:mod:`runtime.net.sync`), runs the rest of the pipeline
(:meth:`runtime.tracker.Tracker.process_detections`), writes ``skeletons/1``
and publishes each frame's skeletons. The wire format
(:mod:`runtime.net.wire`, ``depthskel-net/1``) is documented in docs/NETWORK.md.
"""
