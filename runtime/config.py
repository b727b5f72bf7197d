"""Configuration of every runtime stage: one dataclass per stage.

Each field is a :func:`depthskel.config.option` with its unit and range; the
whole tree is :class:`RuntimeConfig`, loaded from TOML with
``depthskel.config.load(RuntimeConfig, path, overrides)`` and saved beside every
output. ``configs/runtime/default.toml`` lists every key with its default.
"""

from __future__ import annotations

from dataclasses import dataclass

from depthskel.config import option
from depthskel.errors import ConfigError, bad_value
from depthskel.joints import JOINT_NAMES
from forest.smoothing import DEPTH_TOLERANCE_M, RADIUS_M


@dataclass
class CloudConfig:
    """Stage 1: depth image to world-frame point cloud."""

    pixel_stride: int = option(3, "use every n-th pixel of each row and column of the camera images (at the "
                               "focal length stride_focal_px)", lo=1, hi=8)
    stride_focal_px: float = option(
        525.0, "pixels: the focal length at which pixel_stride holds; a camera of focal length fx takes every "
        "round(pixel_stride x fx / this)-th pixel (at least 1), so that every sensor samples a body as densely in "
        "metres (a 320x240 Kinect v1 image every 2nd pixel, a 512x424 Kinect v2 one every 2nd, fx 900 every 5th); "
        "0: pixel_stride for every camera. 320x240 images of the suite's cameras_2 scene, 60 frames multi-fused: "
        "313.2 mm at every 3rd pixel, 42.6 at every 2nd (RUNTIME.md)", lo=0.0, hi=5000.0)
    min_depth: float = option(0.4, "metres: nearer measurements are dropped (sensor minimum range)", lo=0.0, hi=5.0)
    max_depth: float = option(6.5, "metres: farther measurements are dropped (too noisy for people)", lo=0.5, hi=20.0)


@dataclass
class FloorConfig:
    """Stage 2a: the floor plane, from the calibration (z = 0) refined by a plane fit."""

    refine: bool = option(True, "refit the floor plane on points near z = 0 when the calibration is off")
    band: float = option(0.12, "metres: points within this height of z = 0 are floor candidates", lo=0.01, hi=0.5)
    min_points: int = option(500, "fewest floor candidates for a refit (else keep z = 0)", lo=10)
    max_tilt_deg: float = option(5.0, "degrees: largest tilt of a refitted floor accepted", lo=0.0, hi=30.0)
    max_offset: float = option(0.10, "metres: largest height offset of a refitted floor accepted", lo=0.0, hi=0.5)
    refit_every: int = option(30, "frames between floor refits of a camera (the floor does not move)", lo=1)


@dataclass
class BackgroundConfig:
    """Stage 1b: the per-camera background model of fixed cameras (see runtime/background.py)."""

    enabled: bool = option(True, "learn each camera's static room and send only what is in front of it to detection")
    file: str = option("", "start from this saved background (background.npz of an earlier run) instead of learning")
    learn_frames: int = option(
        5, "frames a pixel must be seen with no person on it (net of person_penalty) before its depth is background",
        lo=1, hi=10_000,
    )
    first_frame: bool = option(
        True, "learn the first frame at once wherever no person is detected in it (the demo's coat stand passes the "
        "person test in frames 1, 2 and 4 of one camera: learning it over learn_frames frames reports it)",
    )
    absorb_s: float = option(
        5.0, "seconds a new static surface in front of the background (a chair pushed) stays foreground before it "
        "becomes background", lo=0.0, hi=3600.0,
    )
    person_penalty: int = option(
        1, "frames of evidence a pixel under a detected person gives back (a person found in more than half the "
        "frames is never learned or absorbed)", lo=0, hi=100,
    )
    person_margin_px: int = option(
        2, "cells (of the cloud's pixel stride) around a detected person's pixels that are also kept from learning",
        lo=0, hi=20,
    )
    track_radius: float = option(
        0.4, "metres: pixels within this floor distance of a tracked person are not learned", lo=0.0, hi=2.0,
    )
    forget_evidence: int = option(
        3, "a background learned from at most this many frames that lies in a tracked person's cylinder is "
        "forgotten (learned from a person the camera missed)", lo=0, hi=1000,
    )
    track_bottom: float = option(0.1, "metres: the tracked person's cylinder starts this high (the floor below is "
                                 "background)", lo=0.0, hi=1.0)
    track_top: float = option(2.3, "metres: the tracked person's cylinder ends this high", lo=0.5, hi=4.0)
    far_confirm_frames: int = option(
        2, "consecutive frames a pixel must read farther than its background before the farther depth replaces it "
        "(what was in front has gone; one frame could be noise)", lo=1, hi=100,
    )
    noise_sigmas: float = option(
        3.0, "a pixel nearer than its background by more than this many noise sigmas (plus min_tolerance) is "
        "foreground", lo=0.5, hi=20.0,
    )
    min_tolerance: float = option(0.015, "metres: added to the noise tolerance (depth units, small calibration drift)",
                                  lo=0.0, hi=0.5)
    sigma_a: float = option(0.0012, "metres: constant term a of the sensor's depth noise sigma = a + b (z - z0)^2 "
                            "(Kinect v1, Nguyen et al. 2012)", lo=0.0, hi=0.1)
    sigma_b: float = option(0.0019, "metres per metre^2: quadratic term b of the depth noise", lo=0.0, hi=0.1)
    sigma_z0: float = option(0.4, "metres: reference depth z0 of the depth noise", lo=0.0, hi=5.0)
    min_neighbours: int = option(
        2, "foreground pixels with fewer foreground neighbours (of 8, on the cloud's pixel grid) are noise", lo=0, hi=8
    )


@dataclass
class DetectConfig:
    """Stage 2b: depth-only people detection on each camera's cloud."""

    floor_clearance: float = option(0.03, "metres: points lower than this above the floor are floor", lo=0.0, hi=0.3)
    voxel: float = option(
        0.02, "metres: leaf of the voxel grid of each detection's cloud (paper: 2 cm)", lo=0.005, hi=0.1
    )
    cluster_cell: float = option(0.06, "metres: cell of the occupancy grid that clusters are connected on",
                                 lo=0.02, hi=0.3)
    min_cluster_points: int = option(60, "fewest voxels of a cluster (smaller ones are noise)", lo=1)
    attach_distance: float = option(
        0.15, "metres: a small cluster this close to a person (an arm cut off by occlusion) joins it", lo=0.0, hi=1.0
    )
    max_distance: float = option(
        5.0,
        "metres: farthest person from the camera on the floor plane (beyond ~5 m a Kinect v1's depth noise, "
        "several cm, blurs walls and people alike, so shapes cannot be told apart)",
        lo=0.5, hi=20.0,
    )
    min_height: float = option(1.0, "metres: shortest person (top of the cluster above the floor)", lo=0.3, hi=2.5)
    max_height: float = option(2.3, "metres: tallest person", lo=0.5, hi=3.5)
    min_width: float = option(0.15, "metres: narrowest person (largest horizontal extent)", lo=0.0, hi=2.0)
    max_width: float = option(1.9, "metres: widest person (largest horizontal extent; arms spread reach 1.8)",
                              lo=0.2, hi=4.0)
    head_cell: float = option(0.05, "metres: cell of the height map searched for heads", lo=0.01, hi=0.2)
    head_separation: float = option(0.3, "metres: least distance between two heads on the floor plane", lo=0.1, hi=1.5)
    head_drop: float = option(0.45, "metres: a head is at most this far below the cluster's top", lo=0.05, hi=2.0)
    min_head_support: int = option(
        12, "fewest voxels in the 12 cm x 25 cm cylinder under a height-map peak for it to be a head", lo=1
    )
    min_head_cap_width: float = option(
        0.12, "metres: least horizontal extent of that cylinder's voxels for a peak to be a head (a raised forearm "
        "and hand is 7-10 cm across, a head 16-22 cm)", lo=0.0, hi=1.0,
    )
    reject_objects: bool = option(True, "reject person-sized objects by the shape of the cluster")
    head_slice: list[float] = option(
        [0.0, 0.22], "metres below the head's top: the slice measured as the head", lo=0.0, hi=1.0, length=2
    )
    shoulder_slice: list[float] = option(
        [0.28, 0.45], "metres below the head's top: the slice measured as the shoulders", lo=0.0, hi=1.5, length=2
    )
    torso_band: list[float] = option(
        [0.5, 0.75], "fractions of the head's height between which slices are torso slices (width, flatness)",
        lo=0.0, hi=1.0, length=2,
    )
    feet_height: float = option(
        0.3, "metres: top of the feet (ankles reach ~0.27 m): the stem search starts here, and points below it "
        "carry no floating cluster (feet below a long coat or a skirt)", lo=0.0, hi=1.0,
    )
    stem_top: float = option(
        0.45, "fraction of the head's height up to which stems and poles are searched (below the hips)",
        lo=0.0, hi=1.0,
    )
    head_width_range: list[float] = option(
        [0.08, 0.34], "metres: allowed horizontal extent of the top 22 cm of the head", lo=0.0, hi=2.0, length=2
    )
    shoulder_width_range: list[float] = option(
        [0.25, 1.9], "metres: allowed extent 28-45 cm below the head's top (the shoulders, arms included)",
        lo=0.0, hi=3.0, length=2,
    )
    max_head_shoulder_ratio: float = option(
        0.85, "head extent / shoulder extent above this is not a person (boxes, plants). Seen from the side a "
        "person's head is 20-22 cm deep against 27-30 cm of shoulders: 0.8 rejected such views in the freshly "
        "rendered suite's first frames (cameras_1/2 missed 6 and 5 person-frames, 3 and 2 at 0.85); 0.85 and 0.9 "
        "added no spurious person on either suite nor in the bench's furnished room", lo=0.1, hi=2.0,
    )
    min_torso_width: float = option(0.15, "metres: narrowest torso slice, the larger of its two horizontal extents "
                                    "(rejects poles and stands; measured along the cloud's main axis alone until the "
                                    "eleventh round, it lost people seen side-on with an arm out: suite 46.1 -> 44.5 "
                                    "mm, oblique 58.8 -> 51.1)", lo=0.0, hi=1.0)
    min_leg_width: float = option(
        0.04, "metres: a slice between 0.3 m and 45 % of the head's height narrower than this is a stem or "
        "a pole (plants, coat stands), not a leg (0: off; over the suite recordings 0.04 cut coat-stand "
        "detections from 19 to 6 per 190 camera-frames for 95.2 -> 93.6 % recall; 0.07 costs more recall)",
        lo=0.0, hi=0.5,
    )
    merge_floating_parts: bool = option(True, "a detection that floats above max_float with the space below it in "
                                        "view, within runtime.detect.FRAGMENT_REACH of a person who reaches the "
                                        "floor, is a part of that person (runtime.detect.merge_floating_parts)")
    max_float: float = option(
        0.3, "metres: a cluster whose bottom is higher than this above the floor, carried by points below it "
        "(a pot, a stem, a pole) with the gap between them in view (not hidden by an occluder), is no person",
        lo=0.05, hi=2.0,
    )
    min_width_variation: float = option(
        0.04, "coefficient of variation of slice extents below this is a prism (people standing straight "
        "with arms down go down to ~0.09, single boxes ~0.01-0.02)", lo=0.0, hi=1.0
    )
    max_flat_fraction: float = option(
        0.7, "fraction of torso slices lying on one straight line above this is a flat face", lo=0.0, hi=1.0
    )
    flat_tolerance: float = option(0.008, "metres: RMS distance from a line for a slice to count as flat",
                                   lo=0.0, hi=0.1)
    keep_tracked_radius: float = option(
        0.5, "metres: a cluster that every person test would drop, centred this close on the floor to a confirmed "
        "track the forest is sure of (keep_tracked_confidence), is still a person if it passes the height (from "
        "keep_tracked_min_height) and width tests, where no cluster that passes them all stands near that track: "
        "a tracked person bending, crouching or raising the arms, or seen by one camera with a leg edge-on. The "
        "fusion leaves such a detection out where another camera's passing detection shows the person. Births "
        "still need every test. Sixteenth round: standing_front 15 missed person-frames of 90 -> 0 and its "
        "identity switch gone; suite single-detect missed 93 -> 59, no spurious person added. 0: off",
        lo=0.0, hi=2.0,
    )
    keep_tracked_confidence: float = option(
        0.5, "the forest's mean max-probability over a track's views (track.min_forest_confidence's measure) from "
        "which keep_tracked_radius applies to a confirmed track, once reached for good (bending over, a person's "
        "went 0.60 -> 0.48): people's tracks 0.52-0.62 on the suite; a person-sized plant 0.44 and clutter's first "
        "views 0.47-0.49 keep being tested in full", lo=0.0, hi=1.0,
    )
    keep_tracked_min_height: float = option(
        0.6, "metres: shortest cluster kept by keep_tracked_radius (a tracked person crouching or kneeling is "
        "lower than min_height)", lo=0.1, hi=2.0,
    )

    def validate(self, where: str) -> None:
        if self.min_height >= self.max_height:
            raise ConfigError(bad_value(where, "detect.min_height", self.min_height,
                                        f"< max_height ({self.max_height})"))
        if self.min_width >= self.max_width:
            raise ConfigError(bad_value(where, "detect.min_width", self.min_width, f"< max_width ({self.max_width})"))
        for key in ("head_slice", "shoulder_slice", "torso_band"):
            lo, hi = getattr(self, key)
            if lo >= hi:
                raise ConfigError(bad_value(where, f"detect.{key}", [lo, hi], "[low, high] with low < high"))


@dataclass
class FuseConfig:
    """Stage 3: association of detections across cameras and cloud fusion."""

    gate: float = option(0.6, "metres: farthest floor distance between detections of one person", lo=0.05, hi=3.0)
    voxel: float = option(0.02, "metres: leaf of the voxel grid of the fused cloud", lo=0.005, hi=0.1)
    icp: bool = option(False, "refine each camera's cloud against the reference camera's with ICP")
    icp_iterations: int = option(8, "ICP iterations", lo=1, hi=100)
    icp_max_distance: float = option(0.06, "metres: farthest point pair used by ICP", lo=0.005, hi=0.5)
    icp_max_rotation_deg: float = option(5.0, "degrees: largest ICP rotation accepted", lo=0.0, hi=45.0)
    icp_max_translation: float = option(0.08, "metres: largest ICP translation accepted", lo=0.0, hi=1.0)
    icp_min_pairs: int = option(100, "fewest point pairs for an ICP step", lo=3)
    camera_views: bool = option(True, "a person seen by several cameras also gets each camera's own view "
                                "(frontalized, or its mirrored back view), classified and given joints; per joint "
                                "the fused view's and the cameras' estimates are combined robustly (one "
                                "classification more per camera)")
    camera_views_side_weight: float = option(1.0, "with camera_views, a camera's joint confidences are scaled "
                                             "from this (seeing the person side-on) to 1 (front or back on); on "
                                             "the 10 multi-camera suite recordings 1 (no weighting) 66.7 mm, 0.5 "
                                             "68.7, 0.2 69.7", lo=0.0, hi=1.0)
    view_edge_m: float = option(0.15, "metres: with camera_views, a camera's own view's joint estimates within "
                                "this of an image border the person runs off (the legs of a person near a camera), "
                                "or beyond it, are left out: they are voted from the pixels at the cut "
                                "(runtime.fuse.joints_at_image_edge); so are the fused view's knees and ankles where "
                                "every camera on the view's side cuts them off (0: none are). 11 suite recordings, "
                                "multi-fused, cameras' views only: 0 39.45 mm, 0.1 39.19, 0.15 39.10, 0.2 39.29, "
                                "0.25 39.26; with the fused view's legs at 0.15: 38.93", lo=0.0, hi=1.0)
    camera_views_stride: int = option(6, "with camera_views, classify every k-th pixel of the cameras' views "
                                      "(0: classify.stride, as the fused view; they only add votes and blobs to "
                                      "the fused view's, so a coarser grid does; 11 suite recordings 64.4 mm at "
                                      "2 with every third pixel voting, 63.7 at 4 with every second; with the "
                                      "fused view at classify.stride 4: 4 / 5 / 6 / 8 gave 49.8 / 49.4 / 47.5 / "
                                      "49.2 mm, the old renders 56.7 at 4 and 57.6 at 6, RUNTIME.md)",
                                      lo=0, hi=8)
    camera_views_vote_stride: int = option(2, "with camera_views, every k-th classified pixel of a camera's "
                                           "view casts its votes (0: joints.vote_stride, as the fused view; 2 "
                                           "on the camera_views_stride grid of 6 is every 72nd pixel; 1 there: "
                                           "48.9 mm against 47.5 at 2)",
                                           lo=0, hi=16)
    legs_below_stature: bool = option(True, "with camera_views, a view's hip, knee and ankle estimates higher than "
                                      "a standing person's (runtime.skeleton.views_legs_below_stature: 0.6 / 0.45 / "
                                      "0.25 of the standing height) are left out of the combination. Suite, "
                                      "multi-fused: 47.1 -> 46.3 mm (crouch 56.8 -> 52.3, frontal 57.6 -> 55.3); "
                                      "old renders 56.7 -> 54.7 (oblique 93.1 -> 77.5)")
    separate_feet: bool = option(True, "with camera_views, two ankles combined onto one foot take the other "
                                 "foot where a view saw it (runtime.skeleton.separate_feet; 11 suite recordings "
                                 "63.7 -> 61.3 mm, ankles 129 -> 113)")
    fused_view_weight: float = option(0.0, "with camera_views, the fused view's estimates stand for 1 + this x "
                                      "(cameras fused - 1) cameras' views in the combination (0: one view like "
                                      "each camera's). 11 suite recordings, multi-fused: 0 / 0.5 / 1 / 2 gave "
                                      "42.01 / 42.00 / 42.45 / 43.04 mm; at 0.5 cameras_2 / 3 / 4 31.6 / 29.4 / "
                                      "25.4 -> 31.0 / 28.7 / 24.2 but two_person 38.0 -> 39.4, frontal 52.8 -> "
                                      "54.2 (RUNTIME.md, eighteenth round)", lo=0.0, hi=10.0)
    fit_views: bool = option(True, "with camera_views, each view's joints (the fused view's and every camera's) "
                             "are fitted on their own (their own bone lengths, the track's rules and prediction) "
                             "before the combination, as each camera's chain fits its skeleton in "
                             "multi-skeleton. 11 suite recordings, multi-fused: 42.01 -> 41.46 mm, better on 8 of "
                             "the 10 multi-camera ones (cameras_2 / 3 / 4 31.6 / 29.4 / 25.4 -> 29.8 / 28.2 / 25.0, "
                             "two_person 38.0 -> 36.3), worse on crouch 51.9 -> 54.2 and oblique 46.6 -> 47.9 "
                             "(RUNTIME.md, twentieth round)")
    view_agreement_m: float = option(0.05, "metres: with camera_views, the views are combined a second time, each "
                                     "standing for 1 / (1 + (d / this)^2), d the median distance of its joints "
                                     "from the first combination's (runtime.skeleton.view_agreement; 0: once). 11 "
                                     "suite recordings, multi-fused: 41.46 mm once, 0.02 / 0.03 / 0.05 / 0.10 gave "
                                     "41.16 / 41.21 / 41.06 / 41.29 (at 0.05 calibration 49.0 -> 46.0, crouch 54.2 "
                                     "-> 51.9, cameras_4 25.0 -> 24.1, frontal 52.3 -> 53.9, turn_arms 49.7 -> 50.8; "
                                     "RUNTIME.md, twentieth round)", lo=0.0, hi=1.0)
    camera_views_outlier_m: float = option(0.15, "metres: with camera_views, estimates farther than this from "
                                           "the joint's weighted median are dropped", lo=0.01, hi=2.0)


@dataclass
class FrontalizeConfig:
    """Stage 4: rotation about z so that the person faces the virtual camera."""

    enabled: bool = option(True, "frontalize (false: view the person from the reference camera's side)")
    birth_facing: str = option(
        "auto",
        "front/back choice of a new track: 'auto' ('forest' for a person seen by one camera, 'feet' for one "
        "fused from several: the rules measured right in 100 % and 86 % of those views, before the mirrored "
        "back view), classify both candidates and keep the surer one ('forest'; not when the two views are "
        "mirror images of each other, as for one camera with mirror_back: then the feet), the side the feet "
        "point to ('feet'; the reference camera's side when they are not seen), or the side facing the "
        "reference camera ('camera')",
        choices=("auto", "forest", "feet", "camera"),
    )
    walking_speed: float = option(
        0.4, "metres/second: walking faster than this along the facing axis is evidence of the front", lo=0.0, hi=5.0
    )
    flip_s: float = option(
        0.5, "seconds of evidence against a track's heading (walking backwards, feet pointing back) that turn "
        "its front round (0: never)", lo=0.0, hi=10.0,
    )
    max_turn_rate_deg: float = option(
        360.0, "degrees/second: fastest a track's heading follows the shoulder line (people turn at up to ~360)",
        lo=1.0, hi=3600.0,
    )
    torso_band: list[float] = option(
        [0.62, 0.82], "fractions of the person's height between which the shoulder axis is measured",
        lo=0.0, hi=1.0, length=2,
    )
    recheck_s: float = option(
        0.5, "seconds: how often the forest compares both candidate views of a person seen by one camera, as "
        "evidence for or against the carried heading (0: only at the track's birth)", lo=0.0, hi=60.0,
    )
    mirror_back: bool = option(
        True, "a person whom every camera sees from behind the shoulder line is viewed from behind, mirrored (a "
        "back so seen has a front's relief and sides; the frontal view of it shows the surface from inside): "
        "on the suite 111.7 -> 89.5 mm, one camera from behind 283.7 -> 108.3 mm",
    )
    feet_min_cameras: int = option(
        2, "the feet vote on a carried heading of a person seen by at least this many cameras (2: fused clouds "
        "only). In one camera's cloud they pointed the true way in 29-100 % of the frames (15 one-camera runs of "
        "suite recordings: frontal 29 %, crouch 50 %, two_person 52-62 %; cameras_4 97-100 %); with 1 the "
        "suite's single-detect crouch went 117.9 -> 132.0 mm", lo=1, hi=16,
    )
    forest_margin: float = option(
        0.02, "a recheck votes only when the two views' mean max-probabilities differ by at least this",
        lo=0.0, hi=1.0,
    )
    frontback_model: str = option(
        "models/frontback.onnx", "front/back classifier of the cameras' own depth of a person (forest/frontback.py, "
        "forest train-frontback): where every camera that sees the person stands on one side of the shoulder line "
        "(the two candidate views are then mirror images), it votes on the track's front every frame (not at birth); "
        "a path relative to the repository (or the installed package) or the working directory; empty: off",
    )
    frontback_margin: float = option(
        0.25, "the front/back classifier votes only when its probability is at least this far from 0.5",
        lo=0.0, hi=0.5,
    )
    frontback_max_side_deg: float = option(
        60.0, "degrees: a camera votes with the front/back classifier only when it sees the person within this of "
        "straight from the front or the back (the shipped classifier on held-out images: right in 95 / 89 / 49 / 84 / "
        "95 / 86 % at 0-30 / 30-60 / 60-90 / 90-120 / 120-150 / 150-180 deg of yaw)", lo=0.0, hi=90.0,
    )
    confirm_flip: bool = option(
        True, "a flip that walking backwards did not call for (the feet, the rechecks) is made only if the "
        "forest, classifying both candidate views, is not surer of the carried front by forest_margin: the feet "
        "of a person standing still are seen at 8-18 points of the fused cloud, mostly behind the ankle, and on "
        "the freshly rendered suite turned the frontal recording round for its last 18 frames (99.3 -> 66.4 mm)",
    )


@dataclass
class VirtualConfig:
    """Stage 5: the virtual frontal depth image."""

    renderer: str = option(
        "points", "points: the fused voxel cloud projected point by point; surfaces: each camera's person pixels "
        "as a triangle mesh, z-buffered with back faces culled and the cameras' layers merged (closer to the body "
        "where the cameras see the front, worse joints on the suite so far: see RUNTIME.md)",
        choices=("surfaces", "points"),
    )
    mesh_max_step_m: float = option(0.05, "metres: neighbouring pixels whose depths differ by more are not joined "
                                    "(surfaces)", lo=0.005, hi=0.5)
    mesh_max_slope: float = option(0.0, "neighbours also join across a depth step of up to this many grid spacings "
                                   "(a surface slanted away from the camera: 3 is 72 degrees)", lo=0.0, hi=20.0)
    mesh_noise_sigmas: float = option(2.0, "neighbours also join when their depths differ by up to this many "
                                      "times the difference of two noisy depths (sqrt(2) sigma(z) of the sensor "
                                      "noise in [background]) on top of mesh_max_step_m", lo=0.0, hi=10.0)
    max_triangle_px: int = option(12, "pixels (of the full-size virtual image): a triangle whose image box is "
                                  "wider spans a depth edge and is skipped (surfaces)", lo=1, hi=64)
    cull_back_faces: bool = option(True, "surfaces seen from behind (the camera saw the back) are not drawn")
    merge_m: float = option(0.03, "metres: cameras' surfaces within this of the nearest are averaged into one "
                            "(calibration error), farther ones are hidden (surfaces)", lo=0.0, hi=0.3)
    surface_hole_radius_px: float = option(2.0, "pixels (of the full-size virtual image): hole filling radius of "
                                           "the surfaces renderer (4 joins the legs: see RUNTIME.md)", lo=0.0, hi=20.0)
    surface_see_through: bool = option(True, "also run the see-through test on the surfaces rendering (what is "
                                       "left of the far side at the outlines)")
    surface_scale: float = option(0.5, "the surfaces are rasterized at this fraction of the virtual image's "
                                  "resolution (0.5: the forest's stride-2 grid exactly), then enlarged by nearest "
                                  "neighbour", choices=(0.5, 1.0))

    intrinsics: str = option(
        "training", "virtual camera intrinsics: the forest's training view's (its features are offsets in pixels "
        "times metres, learnt at that focal length), or the reference camera's (the paper; the same where the "
        "cameras are the training view's). Kinect v2 cameras (512x424, fx 365), 60 frames multi-fused: cameras_2 "
        "50.2 -> 47.1 mm, frontal 86.0 -> 56.6, two_person 60.3 -> 50.6 with the training view's; RUNTIME.md",
        choices=("reference", "training"),
    )
    splat_m: float = option(0.0, "metres: draw each point as a square this wide (e.g. the fused cloud's 2 cm voxel "
                            "leaf) so that near surfaces hide far ones; 0: one pixel per point (measured better: "
                            "see RUNTIME.md)", lo=0.0, hi=0.2)
    max_camera_angle_deg: float = option(
        180.0, "degrees: cameras farther than this from the person's facing direction (they see the back) are "
        "left out of the virtual view (180: every camera)", lo=0.0, hi=180.0,
    )
    hole_radius_px: float = option(4.0, "pixels: empty pixels take the nearest projected depth within this (eq. 10)",
                                   lo=0.0, hi=20.0)
    occlusion_window_px: int = option(7, "pixels: window of the see-through test (points behind a hole)", lo=1, hi=31)
    occlusion_margin: float = option(0.08, "metres: a pixel this far behind its window's nearest is a see-through",
                                     lo=0.01, hi=1.0)
    margin_px: int = option(8, "pixels: border kept around the person's box when rendering", lo=0, hi=64)


@dataclass
class ClassifyConfig:
    """Stage 6: per-pixel classification of the virtual image."""

    stride: int = option(4, "classify every n-th foreground pixel of each row and column (every view but the "
                         "cameras' own, fuse.camera_views_stride; 60 frames of the 11 suite recordings, multi-fused, "
                         "2 / 3 / 4 / 5: 50.9 / 50.2 / 49.8 / 51.3 mm, the old renders 57.1 / 57.1 / 56.7; "
                         "single-detect 85.4 at 2, 82.1 at 4; RUNTIME.md)", lo=1, hi=8)
    smooth_radius_m: float = option(
        RADIUS_M, "metres: each classified pixel's part probabilities are averaged over the classified pixels "
        "within this on the body and smooth_depth_tolerance_m in depth, then relabelled (forest.smoothing; "
        "frontal pixel accuracy of the shipped model on its held-out / left-out images 0.716 / 0.686 -> "
        "0.776 / 0.751, forest/FOREST.md); 0 = the forest's own labels", lo=0.0, hi=0.5)
    smooth_depth_tolerance_m: float = option(
        DEPTH_TOLERANCE_M, "metres: neighbours farther in depth than this from the pixel are not averaged",
        lo=0.0, hi=1.0)
    threads: int = option(2, "threads of the classification (the project machine has 2 cores)", lo=1, hi=64)
    backend: str = option(
        "auto", "who walks the forest's trees: 'compiled' (numba over the model file's own tables, forest.compiled: "
        "the same labels and votes, about twice as fast, RUNTIME.md), 'onnxruntime' (the graph), 'auto' (compiled "
        "when numba is installed)", choices=("auto", "compiled", "onnxruntime"))


@dataclass
class JointsConfig:
    """Stage 7: joints from the labelled virtual image."""

    blob_cell: float = option(0.04, "metres: cell of the grid that part blobs are connected on", lo=0.01, hi=0.2)
    min_blob_points: int = option(4, "fewest labelled points of a part blob", lo=1)
    full_confidence_points: int = option(40, "labelled points at which a blob's size no longer lowers confidence", lo=1)
    limb_tolerance: float = option(0.5, "relative: a blob farther than (1 + this) x the expected length is rejected",
                                   lo=0.05, hi=5.0)
    shoulder_band: float = option(
        0.10, "metres: shoulders from the top of the chest blob within this (fallback)", lo=0.01, hi=0.5
    )
    hip_band: float = option(0.08, "metres: hips from the slice of the hip blob within this of its median height",
                             lo=0.01, hi=0.5)
    end_fraction: float = option(0.2, "fraction of a hand/foot blob nearest the forearm/shin taken as its end",
                                 lo=0.01, hi=1.0)
    push_inside: bool = option(True, "push surface centroids along the view ray to joint centres")
    height_prior: bool = option(True, "choose leg-part blobs near their expected height above the floor "
                                "(runtime.joints.PART_HEIGHT_FRACTION)")
    vote_joints: list[str] = option(
        ["head", "neck", "shoulder_left", "shoulder_right", "elbow_left", "elbow_right", "hip_left", "hip_right",
         "knee_left", "knee_right", "ankle_left", "ankle_right"],
        "joints taken from the forest's offset votes (runtime.votes) when the model has them, the others from the "
        "part blobs (the torso, when not listed, is the midpoint of the neck and the hips); names of "
        "depthskel.joints, or 'all' (the default: the joints the votes placed better on the 11 suite recordings "
        "with the mirrored back view, RUNTIME.md; the ankles since the vote stride of 3: 133 / 140 mm against the "
        "blobs' 145 / 133, better on 7 recordings of 11)", choices=("all",) + JOINT_NAMES,
    )
    blend_joints: list[str] = option(
        [], "voted joints whose blob-rule estimate is kept beside the vote's: both go into the per-joint "
        "combination of the views (weighted median, fuse.camera_views_outlier_m outliers), so that where the two "
        "disagree the views decide; names of depthskel.joints (the ankles, measured on the suite with "
        "feet_above_floor: 65.4 -> 65.1 mm, better on 3 recordings by up to 6 mm, worse on 6 by up to 3; off)",
        choices=JOINT_NAMES,
    )
    vote_bandwidth: float = option(0.06, "metres: mean-shift kernel of the joint votes", lo=0.01, hi=0.5)
    vote_stride: int = option(3, "every k-th classified pixel (raster order) casts its votes: the mean shift's "
                              "cost falls with k (mean joint error over the 11 suite recordings: 1 and 2 the same, "
                              "86.4 mm, in an earlier round; now 2 / 3 / 4: 68.6 / 68.3 / 68.2 mm, 4 worse than 3 "
                              "on 6 of the 11)", lo=1, hi=16)
    min_vote_share: float = option(0.05, "a voted joint whose mode holds less than this share of its votes' weight "
                                   "falls back to the blob rule", lo=0.0, hi=1.0)


@dataclass
class TrackConfig:
    """Stage 8: identities and alpha-beta smoothing (Algorithm 1 of the paper)."""

    gate: float = option(0.8, "metres: farthest floor distance between a track and its detection", lo=0.05, hi=5.0)
    birth_hits: int = option(3, "consecutive hits before a track is reported, unless the forest is sure of it "
                             "(sure_birth_confidence). Suite, 60 frames: 2 let through one spurious person-frame (an "
                             "object near a wall the forest rated 0.47, detected for two frames) and missed 6, 3 "
                             "none and 7", lo=1, hi=100)
    death_misses: int = option(10, "consecutive misses after which a track is dropped", lo=1, hi=1000)
    min_forest_confidence: float = option(
        0.38, "a track is reported only while the forest's mean max-probability over its views so far is at "
        "least this (0: off). Measured with the twelfth round's model on seven suite recordings: people's views "
        "0.42-0.80 (per recording means 0.52-0.62), the coat stand's 0.35-0.40 (mean 0.37). The thirteenth round's "
        "4-tree model is less sure: the calibration recording's person 0.39-0.41 in its first frames (0.41-0.43 "
        "before), so 0.4 missed 3 more person-frames; 0.38 and 0.36 gave no spurious person on the suite and the "
        "demo's furnished room. A model of your own wants it measured again; not applied to single-raw, whose view "
        "is the whole image", lo=0.0, hi=1.0,
    )
    sure_birth_confidence: float = option(
        0.5, "a track whose views so far have a mean forest max-probability of at least this is reported from its "
        "first hit, not after birth_hits (0: off). Measured on the suite's first frames with the shipped model: "
        "people's first views 0.48-0.62, clutter 0.47-0.49 and a one-frame split of a person 0.47; clutter that "
        "passes this would pass min_forest_confidence at its second hit anyway", lo=0.0, hi=1.0,
    )
    alpha: float = option(0.6, "alpha-beta filter position gain of the joints", lo=0.0, hi=1.0)
    beta: float = option(0.15, "alpha-beta filter velocity gain of the joints", lo=0.0, hi=2.0)
    hand_alpha: float = option(0.8, "position gain of the wrists (hands move fast)", lo=0.0, hi=1.0)
    hand_beta: float = option(0.3, "velocity gain of the wrists", lo=0.0, hi=2.0)
    joint_gate: float = option(0.5, "metres: a joint measurement this far from its prediction is an outlier",
                               lo=0.01, hi=5.0)
    skeleton: bool = option(True, "a skeleton per track (runtime.skeleton): bone lengths held, left/right of "
                            "limbs kept, implausible frames refused")
    feet_above_floor: bool = option(True, "ankles fitted below the floor are raised to their standing height "
                                    "(runtime.skeleton.feet_above_floor): straight up, or along the floor behind "
                                    "a kneeling knee; needs limb_prior (suite: 66.5 -> 65.4 mm, ankles 133/140 -> "
                                    "124/131, cameras_2 71.2 -> 62.4)")
    level_hips: bool = option(True, "a hip more than runtime.skeleton.HIPS_LEVEL_M above or below the other is "
                              "moved beside it where the track's prediction has it (runtime.skeleton.level_hips; "
                              "suite 65.4 -> 64.9 mm, no recording worse)")
    legs_apart: bool = option(True, "knees (ankles) measured within runtime.skeleton.LEGS_APART_M of each other: "
                              "the one farther from its prediction takes the prediction (runtime.skeleton.legs_apart). "
                              "Suite, multi-fused: 47.4 -> 47.1 mm, ankles 59.7 -> 57.0; old renders 57.6 -> 56.7 "
                              "(cameras_1 67.7 -> 59.3). single-detect 82.1 -> 83.7 on the suite but 84.1 -> 81.5 on "
                              "the old renders, so it is not limited to several cameras as limb swaps are")
    ankles_under_knees: bool = option(True, "an ankle more than runtime.skeleton.ANKLE_OVER_KNEE_M (0: any amount) "
                                      "above its knee is replaced by its prediction, or dropped (runtime.skeleton."
                                      "ankles_under_knees; suite 64.9 -> 64.4 mm, oblique 103.9 -> 99.0, crouch "
                                      "57.8 -> 58.5 with a 0.1 m margin; the margin 0 this round: 52.1 -> 50.9)")
    knee_limit_deg: float = option(20.0, "degrees: an ankle that would bend its knee forward (the wrong way) by "
                                   "more than this is not taken: with camera_views the views' such ankle "
                                   "estimates are left out of the combination, and the track skeleton replaces "
                                   "such an ankle by its prediction (runtime.skeleton.knees_within_limit); 0 "
                                   "turns both off. 11 suite recordings 59.5 -> 56.7 mm, ankles 100 -> 82",
                                   lo=0.0, hi=180.0)
    hold_lengths_s: float = option(2.0, "seconds: bone lengths are measured over a track's first this many "
                                   "seconds, then held", lo=0.0, hi=60.0)
    emit_implausible: bool = option(False, "once the filters have coasted out (max_coast frames), a frame whose "
                                    "skeleton the track skeleton refuses as implausible is emitted as measured, "
                                    "not left out of the frame (a person without a single joint is never "
                                    "reported) (oblique suite recording: 6 -> 3 persons unmatched, mean error "
                                    "109.9 -> 117.9 mm)")
    limb_prior: bool = option(True, "limbs are fitted to lengths within 15 % of their anthropometric share of the "
                              "track's standing height (runtime.skeleton.LIMB_FRACTION_OF_STATURE; off for "
                              "bodies far from adult proportions, e.g. small children)")
    limb_proportions: bool = option(
        True, "each limb's two bones share the sum of their learnt lengths in Winter's proportions (thigh : shin "
        "0.245 : 0.246, upper arm : forearm 0.186 : 0.146; runtime.skeleton.limb_proportions): the votes put "
        "knees and elbows off along their limbs, and the learnt lengths kept it. 11 suite recordings, multi-fused: "
        "41.06 -> 39.75 mm, cameras_4 24.1 -> 20.1")
    hips_below_stature: bool = option(
        True, "hips higher than 0.6 of the track's stature (a standing adult's are at 0.53) are put down to 0.53 "
        "of it (runtime.skeleton.hips_below_stature). 60 frames, multi-fused: the fresh suite 55.3 -> 54.4 mm "
        "(oblique 68.6 -> 64.2 and 2 fewer missed, turn_arms 97.7 -> 92.0, crouch 65.4 -> 63.5, cameras_1 47.1 -> "
        "49.4), the old renders 56.4 -> 56.2",
    )
    max_coast: int = option(3, "frames a joint is predicted without a measurement before it is null", lo=0, hi=100)
    outlier_restart_m: float = option(
        0.2, "metres: a joint measurement beyond joint_gate of its prediction that lies within this of the "
        "previous frame's, rejected too, restarts the joint's filter from the two (the prediction was wrong: a "
        "foot swinging faster than the filter's velocity followed, or a wrist taken on wrong measurements: "
        "turn_arms frames 9-14, 0.87 m off while the right ones were refused); 0: never. For people several "
        "cameras see only: one camera's wrong joints agree with themselves. Eleventh round, 60 frames, "
        "multi-fused: suite 44.2 -> 43.8 mm (turn_arms 62.9 -> 59.4; ungated cameras_1 43.8 -> 46.9), old "
        "renders 53.8 -> 53.2 (turn_arms 68.4 -> 63.0, oblique 72.7 -> 71.0); 0.1 m 44.1 / 53.2 ungated. "
        "Seventh round, ungated: 55.3 -> 54.6, old renders 56.4 -> 56.8 (off then)",
        lo=0.0, hi=2.0,
    )
    coast_velocity: float = option(
        0.5, "factor per frame on the velocity of a joint predicted without a measurement (1: kept): on the "
        "fresh cameras_1 recording a knee's velocity learnt from the first frames' wrong measurements carried "
        "its prediction 0.1 m further off each frame while the gate rejected the right ones. 60 frames, "
        "multi-fused: 0.5 gave the fresh suite 54.4 -> 53.9 mm and the old renders 56.15 -> 56.03, no recording "
        "worse by more than 0.1; 0 gave 54.1 and 56.15", lo=0.0, hi=1.0,
    )
    coast_confidence: float = option(0.5, "confidence factor per frame of prediction without measurement",
                                     lo=0.0, hi=1.0)


@dataclass
class RuntimeConfig:
    """The whole runtime: inputs, mode, outputs and every stage's settings."""

    recording: str = option("", "the depth-rig/1 recording folder")
    out: str = option("", "output folder (skeletons.jsonl, config.toml, video.mp4)")
    model: str = option("", "forest ONNX model; empty: models/forest.onnx of the repository")
    method: str = option(
        "multi-fused", "the pipeline variant", choices=("multi-fused", "single-detect", "single-raw")
    )
    cameras: list[str] = option([], "cameras to use (empty: all of the rig)")
    single_view: str = option("", "single-detect: the one camera to use (empty: the reference camera)")
    video: bool = option(
        False, "write video.mp4 (H.264): every camera's depth with the skeletons, tiled, and the virtual views"
    )
    max_frames: int = option(0, "stop after this many frames (0: all)", lo=0)
    max_frame_gap: int = option(
        30, "frames: longest run of frames missing from every camera accepted in a recording (1 s at 30 fps); "
        "a longer gap is an error naming the file after it (a stray cam0/999999.png)", lo=0,
    )
    camera_threads: int = option(
        1, "threads that turn the cameras' frames into clouds and detections side by side (1: one after another; "
        "with the background model the stage is short numpy steps that hold the GIL, and two threads slowed it: "
        "make bench, furnished room, 2 cameras, 16.5 fps with 2 threads, 18.1 with 1, RUNTIME.md)",
        lo=1, hi=64,
    )
    camera_process: bool = option(
        True, "runtime track and make bench run the cameras' stages (clouds, background, detection) in a second "
        "process, one frame ahead of the person stages, so that both cores work (the same skeletons as frame by "
        "frame; runtime eval runs frame by frame; RUNTIME.md)")
    camera_process_min_frames: int = option(
        300, "with camera_process, runtime track of a recording with fewer frames runs in one process: the "
        "worker's start (about a second) is not won back on a short one (the demo's 45 frames: 13.8 fps in one "
        "process, 11.2 with the worker)", lo=0)
    reader_threads: int = option(
        2, "threads that decode a recording's PNG frames ahead of the pipeline (0: read in the main thread)", lo=0,
        hi=64,
    )
    cloud: CloudConfig = option(CloudConfig(), "depth to point cloud")
    floor: FloorConfig = option(FloorConfig(), "floor plane")
    background: BackgroundConfig = option(BackgroundConfig(), "per-camera background model")
    detect: DetectConfig = option(DetectConfig(), "people detection")
    fuse: FuseConfig = option(FuseConfig(), "multi-camera fusion")
    frontalize: FrontalizeConfig = option(FrontalizeConfig(), "frontalization")
    virtual: VirtualConfig = option(VirtualConfig(), "virtual frontal depth image")
    classify: ClassifyConfig = option(ClassifyConfig(), "per-pixel classification")
    joints: JointsConfig = option(JointsConfig(), "joint extraction")
    track: TrackConfig = option(TrackConfig(), "tracking")
