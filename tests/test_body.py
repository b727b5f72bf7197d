"""Procedural body: joints inside, part layout and sides, grounding, stature,
shape variation, mesh health, pose sampler."""

from __future__ import annotations

import numpy as np
import pytest

from depthskel.joints import JOINT_IDS, N_JOINTS
from depthskel.parts import N_PARTS, PART_IDS, PART_NAMES
from synth import skeleton as sk
from synth.body import BodyModel, BodyShape, posed_mesh_check, sample_shape, winding_number
from synth.pose import (
    JOINT_LIMITS_DEG,
    POSE_KINDS,
    Pose,
    arms_clear_of_body,
    interpolate_pose,
    rot_z,
    sample_pose,
    walk_cycle,
)

COARSE_VOXEL_M = 0.02
"""metres: coarser grid for the tests that only measure extents (faster builds)."""

LEFT_PARTS = [i for i, n in enumerate(PART_NAMES) if n.endswith("_left")]
RIGHT_PARTS = [i for i, n in enumerate(PART_NAMES) if n.endswith("_right")]


@pytest.fixture(scope="module")
def bodies():
    """Three sampled bodies of the real resolution, built once for the module."""
    rng = np.random.default_rng(7)
    shapes = [sample_shape(rng) for _ in range(2)]
    shapes.append(BodyShape(sex=0.0, bust=0.8, bmi=30.0, lower_garment="dress", hem_height=0.25,
                            skirt_flare=0.8, hair_volume=0.9, hair_length_m=0.3, stature_m=1.58))
    return [BodyModel(s) for s in shapes]


def _body_frame(posed, points):
    """World points -> the body's own frame (faces +x, left +y) about its pelvis projection."""
    c = np.array([*posed_xy(posed), 0.0])
    return (points - c) @ rot_z(posed.heading_rad)


def posed_xy(posed):
    j = posed.joints
    return 0.5 * (j[JOINT_IDS["hip_left"], :2] + j[JOINT_IDS["hip_right"], :2])


def test_spec_joints_lie_inside_the_mesh(bodies):
    rng = np.random.default_rng(3)
    for model in bodies:
        poses = [Pose()] + [sample_pose(rng, kind=k) for k in ("stand", "walk", "reach", "crouch", "arms_raised")]
        for pose in poses:
            posed = model.pose(pose)
            w = winding_number(posed.vertices, posed.faces, posed.joints)
            outside = [n for n, wi in zip(JOINT_IDS, w, strict=True) if wi < 0.5]
            assert not outside, f"{pose.kind}: joints outside the mesh: {outside} (winding {np.round(w, 2)})"


def test_every_part_has_faces_and_sides_are_the_bodys_own(bodies):
    for model in bodies:
        counts = np.bincount(model.face_parts, minlength=N_PARTS + 1)
        assert counts[0] == 0 and np.all(counts[1:] > 0), counts
        cent = model.rest_vertices[model.faces].mean(axis=1)
        # rest pose, body frame: every left face lies on +y, every right face on -y
        for pid in LEFT_PARTS:
            assert np.all(cent[model.face_parts == pid, 1] > -0.005), PART_NAMES[pid]
        for pid in RIGHT_PARTS:
            assert np.all(cent[model.face_parts == pid, 1] < 0.005), PART_NAMES[pid]
    # after a heading rotation the left parts still lie on the body's own left
    model = bodies[0]
    for heading in (0.0, 2.0, -2.5):
        pose = Pose(heading_rad=heading, position_xy=(1.0, -0.5))
        posed = model.pose(pose)
        c = _body_frame(posed, posed.vertices[posed.faces].mean(axis=1))
        world_c = posed.vertices[posed.faces].mean(axis=1)
        for pid in LEFT_PARTS:
            assert c[posed.face_parts == pid, 1].mean() > 0.02, PART_NAMES[pid]
        for pid in RIGHT_PARTS:
            assert c[posed.face_parts == pid, 1].mean() < -0.02, PART_NAMES[pid]
        # the left hand is where "left" is for a body facing `heading`: +90 degrees from the front
        left_dir = np.array([-np.sin(heading), np.cos(heading)])
        hand = world_c[posed.face_parts == PART_IDS["hand_left"], :2].mean(axis=0) - np.array([1.0, -0.5])
        assert hand @ left_dir > 0.3


def test_part_extents_follow_the_label_table(bodies):
    model = bodies[0]
    skel = model.skeleton
    cent = model.rest_vertices[model.faces].mean(axis=1)
    parts = model.face_parts
    head = cent[(parts == PART_IDS["head"]) & (model.face_kind != 2)]
    assert head[:, 2].min() > skel.chin_z - 0.01
    hair = cent[model.face_kind == 2]
    assert np.all(parts[model.face_kind == 2] == PART_IDS["head"]) and (
        len(hair) == 0 or hair[:, 2].max() > skel.chin_z
    )
    neck = cent[parts == PART_IDS["neck"], 2]
    assert neck.min() > skel.shoulder_top_z - 0.01 and neck.max() < skel.chin_z + 0.01
    assert cent[parts == PART_IDS["chest_left"], 2].min() > skel.navel_z - 0.01
    hip = cent[np.isin(parts, [PART_IDS["hip_left"], PART_IDS["hip_right"]]), 2]
    assert hip.max() < skel.navel_z + 0.01
    for side, t in (("left", "l"), ("right", "r")):
        d = np.linalg.norm(cent[parts == PART_IDS[f"elbow_{side}"]] - skel.position(f"elbow_{t}"), axis=1)
        assert d.max() < 0.10
        d = np.linalg.norm(cent[parts == PART_IDS[f"knee_{side}"]] - skel.position(f"knee_{t}"), axis=1)
        # fabric gathered around the knee (knee_bulk_m) lies that much further out
        assert d.max() < 0.12 + model.shape.knee_bulk_m
        d = np.linalg.norm(cent[parts == PART_IDS[f"shoulder_{side}"]] - skel.position(f"shoulder_{t}"), axis=1)
        assert d.max() < 0.12
        # hand beyond the wrist, foot below / in front of the ankle
        w, e = skel.position(f"wrist_{t}"), skel.position(f"elbow_{t}")
        axis = (w - e) / np.linalg.norm(w - e)
        assert np.all((cent[parts == PART_IDS[f"hand_{side}"]] - w) @ axis > -0.03)
        assert cent[parts == PART_IDS[f"foot_{side}"], 2].max() < skel.position(f"ankle_{t}")[2] + 0.05


def test_standing_bodies_are_grounded_and_have_their_stature():
    rng = np.random.default_rng(11)
    for stature in (1.50, 1.75, 1.95):
        shape = BodyShape(stature_m=stature, hair_volume=0.0, hair_length_m=0.0)
        model = BodyModel(shape, voxel_m=COARSE_VOXEL_M)
        rest = model.pose(Pose())
        assert abs(rest.vertices[:, 2].max() - stature) < 0.02
        for _ in range(3):
            posed = model.pose(sample_pose(rng, kind="stand"))
            feet = np.isin(posed.face_parts, [PART_IDS["foot_left"], PART_IDS["foot_right"]])
            assert abs(posed.vertices[posed.faces[feet]].reshape(-1, 3)[:, 2].min()) < 1e-3
            assert posed.vertices[:, 2].min() > -1e-9


def _extent(model, part_names, axis=1):
    ids = [PART_IDS[n] for n in part_names]
    v = model.rest_vertices[model.faces[np.isin(model.face_parts, ids)]].reshape(-1, 3)
    return v[:, axis].max() - v[:, axis].min()


def test_shape_parameters_change_the_mesh():
    narrow = BodyModel(BodyShape(shoulder_width=0.9), voxel_m=COARSE_VOXEL_M)
    wide = BodyModel(BodyShape(shoulder_width=1.1), voxel_m=COARSE_VOXEL_M)
    assert (
        _extent(wide, ["shoulder_left", "shoulder_right"]) > _extent(narrow, ["shoulder_left", "shoulder_right"]) + 0.04
    )
    slim_hips = BodyModel(BodyShape(hip_width=0.9), voxel_m=COARSE_VOXEL_M)
    wide_hips = BodyModel(BodyShape(hip_width=1.1), voxel_m=COARSE_VOXEL_M)
    assert _extent(wide_hips, ["hip_left", "hip_right"]) > _extent(slim_hips, ["hip_left", "hip_right"]) + 0.02
    thin = BodyModel(BodyShape(bmi=18.0), voxel_m=COARSE_VOXEL_M).pose(Pose()).to_trimesh()
    heavy = BodyModel(BodyShape(bmi=34.0), voxel_m=COARSE_VOXEL_M).pose(Pose()).to_trimesh()
    assert heavy.volume > 1.35 * thin.volume
    # a skirt is one volume around both legs: at mid-thigh height the section is wider than trousers
    z = 0.38 * 1.75
    def width_at(model):
        v = model.rest_vertices
        band = v[np.abs(v[:, 2] - z) < 0.02]
        band = band[np.abs(band[:, 1]) < 0.3]
        return band[:, 1].max() - band[:, 1].min()
    skirt = BodyModel(BodyShape(lower_garment="skirt", hem_height=0.25, skirt_flare=1.0), voxel_m=COARSE_VOXEL_M)
    trousers = BodyModel(BodyShape(lower_garment="trousers"), voxel_m=COARSE_VOXEL_M)
    assert width_at(skirt) > width_at(trousers) + 0.05


def test_posing_keeps_the_mesh_connected_and_closed(bodies):
    rng = np.random.default_rng(5)
    for model in bodies:
        rest = posed_mesh_check(model.pose(Pose()))
        assert rest["components"] == 1 and rest["is_watertight"]
        for kind in ("walk", "crouch", "arms_raised"):
            posed = model.pose(sample_pose(rng, kind=kind))
            health = posed_mesh_check(posed)
            # skinning moves vertices, never the connectivity
            assert health == rest
            assert 10_000 <= len(posed.faces) <= 60_000
            assert posed.joints.shape == (N_JOINTS, 3) and posed.face_parts.dtype == np.uint8


def test_pose_sampler_respects_limits_and_keeps_arms_out_of_the_trunk():
    rng = np.random.default_rng(0)
    for kind in POSE_KINDS:
        for _ in range(6):
            pose = sample_pose(rng, kind=kind)
            assert pose.kind == kind and -np.pi <= pose.heading_rad < np.pi
            for name, R in pose.rotations.items():
                assert name in sk.ROTATABLE
                assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(R), 1.0)
            assert arms_clear_of_body(pose)
    # knee flexion never bends the knee forward (the shin rotates about +y by a non-negative angle)
    for _ in range(20):
        R = sample_pose(rng).rotations.get("knee_l", np.eye(3))
        angle = np.degrees(np.arctan2(R[0, 2], R[0, 0]))
        assert JOINT_LIMITS_DEG["knee_flexion"][0] - 1e-6 <= angle <= JOINT_LIMITS_DEG["knee_flexion"][1] + 1e-6
    with pytest.raises(ValueError):
        sample_pose(rng, kind="moonwalk")
    pose = sample_pose(rng, kinds_weights={"crouch": 1.0})
    assert pose.kind == "crouch"


def test_arm_through_the_chest_is_rejected():
    from synth.pose import rotation_between, set_arm

    # rest A-pose upper arm, forearm turned straight toward the right: from the
    # elbow (~36 cm out) the 25 cm forearm ends ~10 cm left of the midline, in the waist
    rest_dir = sk.rest_arm_direction(1)
    rot = {"elbow_l": rotation_between(rest_dir, [0.0, -1.0, 0.0])}
    assert not arms_clear_of_body(Pose(rot))
    rot = {"elbow_l": rotation_between(rest_dir, [1.0, 0.0, 0.0])}  # forearm pointing forward
    assert arms_clear_of_body(Pose(rot))
    set_arm(rot, 1, elevation=20.0, azimuth=80.0, elbow=15.0)
    assert arms_clear_of_body(Pose(rot))


def test_batched_arm_rotations_are_set_arm():
    from synth.pose import arm_rotations, set_arm

    rng = np.random.default_rng(3)
    draws = np.column_stack([rng.uniform(0, 180, 50), rng.uniform(-50, 130, 50), rng.uniform(-60, 60, 50),
                             rng.uniform(0, 145, 50), rng.uniform(-60, 60, 50), rng.uniform(-70, 70, 50)])
    for side in (1, -1):
        batch = arm_rotations(side, draws)
        for i, d in enumerate(draws):
            rot: dict = {}
            set_arm(rot, side, elevation=d[0], azimuth=d[1], twist=d[2], elbow=d[3], wrist=d[4], pronation=d[5])
            assert rot.keys() == batch.keys()
            for name, R in rot.items():
                np.testing.assert_allclose(batch[name][i], R, atol=1e-12)
    with pytest.raises(ValueError, match=r"expected shape \(n, 6\)"):
        arm_rotations(1, draws[:, :4])


def test_touch_poses_rest_a_hand_on_the_body():
    """The touch kind puts palms on the hips, thighs, belly, chest or head: far nearer the body than the
    sampler's other kinds, and never inside the trunk or a thigh."""
    from synth.pose import TOUCH_STANDOFF

    skel = sk.rest_skeleton(BodyShape())

    def nearest_body_axis_m(pose):
        P = sk.forward_kinematics(skel.offsets, pose.local_rotations())[:, :3, 3]
        out = []
        for t in "lr":
            palm = 0.5 * (P[sk.INDEX[f"wrist_{t}"]] + P[sk.INDEX[f"hand_end_{t}"]])
            axes = [("hip_l", "knee_l"), ("hip_r", "knee_r"), ("pelvis", "neck_base"), ("neck_base", "head_top")]
            d = []
            for a, b in axes:
                a, b = P[sk.INDEX[a]], P[sk.INDEX[b]]
                u = np.clip(np.dot(palm - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
                d.append(np.linalg.norm(palm - (a + u * (b - a))))
            out.append(min(d))
        return min(out)

    rng = np.random.default_rng(11)
    touch = [sample_pose(rng, kind="touch") for _ in range(30)]
    other = [sample_pose(rng, kind=k) for k in ("stand", "reach", "lean") for _ in range(10)]
    assert all(arms_clear_of_body(p) and p.kind == "touch" for p in touch)
    near = np.array([nearest_body_axis_m(p) for p in touch])
    far = np.array([nearest_body_axis_m(p) for p in other])
    # a resting palm sits at its contact's standoff from the axis (the hip's is the largest, ~0.19 m)
    resting = near < (max(TOUCH_STANDOFF.values()) + 0.02) * skel.stature
    assert resting.mean() >= 0.8, near
    assert np.median(near) < np.median(far) - 0.05, (np.median(near), np.median(far))


def test_interpolation_and_walk_cycle():
    a, b = walk_cycle(0.0, heading_rad=3.0), walk_cycle(0.5, heading_rad=-3.0, position_xy=(1.0, 0.0))
    start, end = interpolate_pose(a, b, 0.0), interpolate_pose(a, b, 1.0)
    for n in a.rotations:
        assert np.allclose(start.rotations[n], a.rotations[n], atol=1e-9)
        assert np.allclose(end.rotations[n], b.rotations[n], atol=1e-9)
    mid = interpolate_pose(a, b, 0.5)
    # heading goes the short way through pi, not through 0
    assert abs(abs(mid.heading_rad) - np.pi) < 1e-9 and mid.position_xy == (0.5, 0.0)
    assert all(np.allclose(walk_cycle(0.0).rotations[n], walk_cycle(1.0).rotations[n]) for n in a.rotations)
    # half a cycle later the legs have swapped roles
    skel = sk.rest_skeleton(BodyShape())
    P0 = sk.forward_kinematics(skel.offsets, walk_cycle(0.25).local_rotations())[:, :3, 3]
    P1 = sk.forward_kinematics(skel.offsets, walk_cycle(0.75).local_rotations())[:, :3, 3]
    left, right = sk.INDEX["ankle_l"], sk.INDEX["ankle_r"]
    assert P0[left, 0] > P0[right, 0] + 0.2 and P1[right, 0] > P1[left, 0] + 0.2


def test_shape_validation_and_sampling():
    with pytest.raises(ValueError, match="stature_m"):
        BodyShape(stature_m=2.5)
    with pytest.raises(ValueError, match="lower_garment"):
        BodyShape(lower_garment="kilt")
    rng = np.random.default_rng(1)
    shapes = [sample_shape(rng) for _ in range(300)]
    statures = np.array([s.stature_m for s in shapes])
    assert statures.min() >= 1.45 and statures.max() <= 2.0 and statures.std() > 0.06
    assert {s.lower_garment for s in shapes} == {"trousers", "shorts", "skirt", "dress"}
    sex = np.array([s.sex for s in shapes])
    assert np.corrcoef(sex, statures)[0, 1] > 0.3  # men are taller on average
    assert any(s.hair_volume == 0.0 for s in shapes) and any(s.hair_length_m > 0.2 for s in shapes)


def test_skinning_weights_are_normalised(bodies):
    W = bodies[0].weights
    row_sums = np.asarray(W.sum(axis=1)).ravel()
    assert np.allclose(row_sums, 1.0)
    assert np.diff(W.indptr).max() <= 4
