"""Small inputs several test files share."""

from depthskel.camera import Intrinsics

BVH_HIERARCHY = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT LeftUpLeg { OFFSET 10 0 0 CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT LeftLeg { OFFSET 0 -45 0 CHANNELS 3 Zrotation Xrotation Yrotation End Site { OFFSET 0 -45 0 } } }
  JOINT RightUpLeg { OFFSET -10 0 0 CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT RightLeg { OFFSET 0 -45 0 CHANNELS 3 Zrotation Xrotation Yrotation End Site { OFFSET 0 -45 0 } } }
  JOINT Spine { OFFSET 0 20 0 CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Neck { OFFSET 0 40 0 CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT Head { OFFSET 0 10 0 CHANNELS 3 Zrotation Xrotation Yrotation End Site { OFFSET 0 15 0 } } } }
}
MOTION
"""
"""A 7-joint BVH hierarchy (27 channels a frame), centimetres, up to its MOTION line."""

BVH_CHANNELS = 6 + 3 * 7
"""Channels a frame of :data:`BVH_HIERARCHY`."""

SKEWED_KINECT = Intrinsics(width=640, height=480, fx=525.0, fy=531.5, cx=318.25, cy=242.75)
"""Kinect v1 size, fx != fy and an off-centre principal point, so that swapped K entries show."""
