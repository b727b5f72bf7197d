"""Motion-capture pose sets (synth.posefit, synth.poseset), the left-out body family and the
footwear / trouser solids of synth.body."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest

from depthskel import config as cfglib
from depthskel.errors import ConfigError, DataError
from depthskel.parts import PART_IDS
from synth import generate, posefit, poseset
from synth import skeleton as sk
from synth.bvh import load_bvh
from synth.pose import Pose, set_arm, set_leg
from synth.shape import BodyShape

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
TRAIN_SET = ROOT / "synth" / "data" / "cmu_poses.npz"
HELD_SET = ROOT / "synth" / "data" / "cmu131_poses.npz"
EXTRA_SET = ROOT / "synth" / "data" / "cmu_extra_poses.npz"


@pytest.fixture(scope="module")
def rest():
    return sk.rest_skeleton(BodyShape())


def _positions(rest, rotations):
    return sk.forward_kinematics(rest.offsets, rotations)[..., :3, 3]


def _points_of(rest, R):
    """Our own posed skeleton as 'file' positions for map-free fitting (the keys fit_rotations reads)."""
    P = _positions(rest, R)
    ix = sk.INDEX
    pts = {n: P[:, ix[n]] for n in ("pelvis", "hip_l", "hip_r", "knee_l", "knee_r", "ankle_l", "ankle_r",
                                     "toe_l", "toe_r", "shoulder_l", "shoulder_r", "elbow_l", "elbow_r",
                                     "wrist_l", "wrist_r", "neck_base", "head", "head_top", "hand_end_l",
                                     "hand_end_r")}
    pts["spine_low"], pts["spine_high"] = P[:, ix["spine_lower"]], P[:, ix["chest"]]
    return pts


def test_fit_reproduces_the_limbs_of_a_known_pose(rest):
    # hip flexed 40 deg, knee 70, ankle 10 (left); right arm out 80 deg, elbow 60: hand-checkable hinges
    rot: dict = {}
    set_leg(rot, 1, flexion=40.0, knee=70.0, ankle=10.0)
    set_leg(rot, -1, flexion=-10.0, knee=20.0)
    set_arm(rot, -1, elevation=80.0, azimuth=90.0, elbow=60.0)  # <= 80: no clavicle lift (not fitted)
    set_arm(rot, 1, elevation=20.0, azimuth=80.0, elbow=30.0)
    R = Pose(rotations=rot).local_rotations()[None]
    R_fit, heading = posefit.fit_rotations(_points_of(rest, R), rest, calibrate_feet=False)
    P, Q = _positions(rest, R)[0], _positions(rest, R_fit)[0]
    assert abs(heading[0]) < 1e-9
    # bone directions are matched exactly; the joints move only by the ~2 deg backward pitch of the
    # fit's trunk-axis pelvis and chest frames (posefit.fit_rotations): ~1 mm at the knees, ~2 cm at
    # the shoulders and everything below them
    for j in ("knee_l", "ankle_l", "toe_l", "knee_r", "ankle_r"):
        assert np.linalg.norm(P[sk.INDEX[j]] - Q[sk.INDEX[j]]) < 0.002, j
    for j in ("elbow_r", "wrist_r", "elbow_l", "wrist_l"):
        assert np.linalg.norm(P[sk.INDEX[j]] - Q[sk.INDEX[j]]) < 0.025, j
        # the arm's own bones are parallel to the originals
        side = j[-1]
        a, b = ("elbow_" + side, "wrist_" + side) if j.startswith("elbow") else ("wrist_" + side, "hand_end_" + side)
        cos = np.dot(P[sk.INDEX[b]] - P[sk.INDEX[a]], Q[sk.INDEX[b]] - Q[sk.INDEX[a]]) / (
            np.linalg.norm(P[sk.INDEX[b]] - P[sk.INDEX[a]]) * np.linalg.norm(Q[sk.INDEX[b]] - Q[sk.INDEX[a]]))
        assert cos > 1 - 1e-9, j
    # the knee / elbow bend about their hinge: the fitted local rotations are within a few degrees of
    # the ones set_leg / set_arm made (the hinge is taken from the bone plane; the rest leg and arm are
    # not exactly straight, which leaves a small twist)
    for j in ("knee_l", "elbow_r", "hip_l"):
        D = R_fit[0, sk.INDEX[j]].T @ R[0, sk.INDEX[j]]
        assert np.degrees(np.arccos(np.clip((np.trace(D) - 1) / 2, -1, 1))) < 6.0, j
    assert not posefit.limit_violations(R_fit, rest).any()


@pytest.mark.parametrize("name", ["cmu_style.bvh", "mixamo_style.bvh"])
def test_position_fit_agrees_with_the_rotation_retarget(name, rest):
    """On files with a clean T-pose rest both retargets put the legs and arms in the same place."""
    text = (DATA / name).read_text()
    names, parents, pos, _ = posefit.bvh_joint_positions(text, name)
    R_fit, heading = posefit.fit_rotations(posefit.map_positions(names, parents, pos, name), rest)
    ref = load_bvh(DATA / name)
    for f in range(ref.n_frames):
        a = _positions(rest, ref.rotations[f])
        b = _positions(rest, R_fit[f])
        for j in ("knee_l", "ankle_l", "wrist_l", "elbow_r"):
            # the two differ only by where each puts the pelvis' pitch (trunk axis vs first spine joint)
            assert np.linalg.norm((a[sk.INDEX[j]] - a[0]) - (b[sk.INDEX[j]] - b[0])) < 0.05, (f, j)
        assert abs(np.angle(np.exp(1j * (heading[f] - ref.heading_rad[f])))) < np.radians(3)


def test_bvh_positions_follow_the_channels():
    text = """HIERARCHY
ROOT Hips
{ OFFSET 0 0 0 CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT LeftUpLeg { OFFSET 10 0 0 CHANNELS 3 Zrotation Yrotation Xrotation
    End Site { OFFSET 0 -40 0 } } }
MOTION
Frames: 2
Frame Time: 0.5
1 2 3 0 0 0 0 0 0
0 0 0 90 0 0 0 0 0
"""
    names, parents, pos, fps = posefit.bvh_joint_positions(text, "t.bvh")
    assert names == ["Hips", "LeftUpLeg", "LeftUpLeg/end"] and list(parents) == [-1, 0, 1] and fps == 2.0
    np.testing.assert_allclose(pos[0], [[1, 2, 3], [11, 2, 3], [11, -38, 3]], atol=1e-9)
    # root turned +90 deg about z: x -> y, the leg's end (0, -40, 0) -> (40, 0, 0)
    np.testing.assert_allclose(pos[1], [[0, 0, 0], [0, 10, 0], [40, 10, 0]], atol=1e-9)


def test_zero_offset_joints_and_character_creator_names():
    hahne = (Path(__file__).parent / "data" / "cmu_style.bvh").read_text()
    names, parents, pos, _ = posefit.bvh_joint_positions(hahne, "cmu_style.bvh")
    P = posefit.map_positions(names, parents, pos, "cmu_style.bvh")
    assert np.linalg.norm(P["neck_base"] - P["spine_high"], axis=-1).min() > 1e-6  # distinct spine points
    from synth.bvh import map_joint_name

    assert [map_joint_name(n) for n in ("CC_Base_L_Thigh", "CC_Base_R_Calf", "CC_Base_L_Upperarm",
                                        "CC_Base_R_Forearm", "CC_Base_L_ToeBase")] == \
        ["hip_l", "knee_r", "shoulder_l", "elbow_r", "toe_l"]


def test_limits_flag_impossible_knees(rest):
    rot: dict = {}
    set_leg(rot, 1, knee=90.0)
    R_ok = Pose(rotations=rot).local_rotations()
    R_bad = R_ok.copy()
    R_bad[sk.INDEX["knee_l"]] = posefit._axis_angle(np.array([[0.0, 1.0, 0.0]]), np.radians([175.0]))[0]
    assert list(posefit.limit_violations(np.stack([R_ok, R_bad]), rest)) == [False, True]


def test_mirror_swaps_sides(rest):
    rot: dict = {}
    set_leg(rot, 1, flexion=50.0, knee=80.0)
    R = Pose(rotations=rot).local_rotations()[None]
    M = poseset._mirror(R)
    P, Q = _positions(rest, R)[0], _positions(rest, M)[0]
    flip = np.array([1.0, -1.0, 1.0])
    np.testing.assert_allclose(Q[sk.INDEX["knee_r"]], P[sk.INDEX["knee_l"]] * flip, atol=1e-9)
    np.testing.assert_allclose(Q[sk.INDEX["ankle_l"]], P[sk.INDEX["ankle_r"]] * flip, atol=1e-9)


def test_committed_pose_sets_are_valid_and_disjoint(rest):
    train, held = poseset.load_pose_set(str(TRAIN_SET)), poseset.load_pose_set(str(HELD_SET))
    extra = poseset.load_pose_set(str(EXTRA_SET))
    assert len(train) >= 10000 and len(held) >= 20 and len(extra) >= 1000
    assert all(poseset.subject_of(c) != 131 for c in train.clips + extra.clips)
    assert all(poseset.subject_of(c) == 131 for c in held.clips)
    # the extra set holds subjects the main set lacks, every one named in its sources list
    train_subjects = {poseset.subject_of(c) for c in train.clips}
    extra_subjects = {poseset.subject_of(c) for c in extra.clips}
    assert len(extra_subjects) >= 75 and not train_subjects & extra_subjects
    sources = (ROOT / "synth" / "data" / "cmu_extra_sources.txt").read_text()
    assert all(f"\n{s:03d}: " in sources for s in extra_subjects)
    for ps in (train, extra):
        assert "CMU Graphics Lab Motion Capture Database" in ps.source
    for ps in (train, held, extra):
        R = np.broadcast_to(np.eye(3), (len(ps), sk.N_INTERNAL, 3, 3)).copy()
        for k, n in enumerate(ps.joints):
            R[:, sk.INDEX[n]] = ps.rotations[:, k]
        # float16 storage moves angles by < 0.1 deg: the stored poses stay inside the limits
        assert posefit.limit_violations(R, rest, tolerance_deg=10.5).mean() == 0.0
        assert ps.mirrored.sum() == len(ps) // 2


def test_bad_pose_sets_name_file_and_key(tmp_path):
    with pytest.raises(DataError, match="not found"):
        poseset.load_pose_set(str(tmp_path / "none.npz"))
    good = dict(np.load(TRAIN_SET))
    for key, value, msg in (("quaternions", None, "key 'quaternions' missing"),
                            ("quaternions", good["quaternions"][:, :3], "key 'quaternions': expected shape"),
                            ("joints", np.array(["knee_l"] * len(good["joints"][:-1]) + ["elbow_x"]),
                             "unknown joints")):
        bad = dict(good)
        if value is None:
            bad.pop(key)
        else:
            bad[key] = value
        path = tmp_path / f"bad_{key}_{len(msg)}.npz"
        buf = io.BytesIO()
        np.savez(buf, **bad)
        path.write_bytes(buf.getvalue())
        with pytest.raises(DataError, match=msg):
            poseset.load_pose_set(str(path))


def test_shape_family_is_kept_apart():
    train = cfglib.load(generate.SynthConfig, ROOT / "configs" / "synth" / "tiny.toml")
    left = cfglib.load(generate.SynthConfig, ROOT / "configs" / "synth" / "tiny.toml", {"shapes.family": "leftout"})
    rng = np.random.default_rng(3)
    assert not any(generate.in_leftout_family(generate._sample_shape(train, rng), train.shapes) for _ in range(200))
    shapes = [generate._sample_shape(left, rng) for _ in range(40)]
    assert all(s.lower_garment == "dress" or s.stature_m >= 1.85 for s in shapes)
    with pytest.raises(ConfigError, match="shapes.leftout_garments"):
        cfglib.load(generate.SynthConfig, ROOT / "configs" / "synth" / "tiny.toml",
                    {"shapes.leftout_garments": ["kilt"]})
    with pytest.raises(ConfigError, match="poses.pose_set"):
        cfglib.load(generate.SynthConfig, ROOT / "configs" / "synth" / "tiny.toml", {"poses.pose_set": "no.npz"})


def test_shoes_boots_and_trousers_change_the_legs():
    from synth.body import BodyModel

    bare = BodyModel(BodyShape(lower_garment="shorts"))
    shoe = BodyModel(BodyShape(lower_garment="shorts", shoe="shoe", shoe_bulk_m=0.012))
    boot = BodyModel(BodyShape(lower_garment="shorts", shoe="boot", shoe_bulk_m=0.008, boot_height=0.6))
    straight = BodyModel(BodyShape())
    wide = BodyModel(BodyShape(trouser_flare=1.0, knee_bulk_m=0.02))
    feet = [PART_IDS["foot_left"], PART_IDS["foot_right"]]
    # a shoe's sole lies below the bare soles (the body is grounded on it)
    assert shoe.rest_vertices[:, 2].min() < bare.rest_vertices[:, 2].min() - 0.01
    for b in (shoe, boot):
        c = b.rest_vertices[b.faces].mean(axis=1)
        assert np.all(np.isin(b.face_parts[c[:, 2] < 0.0], feet))  # the sole is foot
    # the boot shaft is labelled by the shin under it, and stands off the bare shin
    kn, an = boot.skeleton.position("knee_l"), boot.skeleton.position("ankle_l")
    z = an[2] + 0.4 * (kn[2] - an[2])

    def leg_width(body):
        v = body.rest_vertices
        sel = (np.abs(v[:, 2] - z) < 0.01) & (v[:, 1] > 0.02)
        return v[sel, 1].max() - v[sel, 1].min()

    c = boot.rest_vertices[boot.faces].mean(axis=1)
    at = (np.abs(c[:, 2] - z) < 0.01) & (c[:, 1] > 0.02)
    assert np.all(boot.face_parts[at] == PART_IDS["shin_left"])
    assert leg_width(boot) > leg_width(bare) + 0.008
    assert leg_width(wide) > leg_width(straight) + 0.02


def test_generalization_section_lists_both_sets():
    from forest import make_model

    def result(frontal, knee):
        parts = {p: 0.5 for p in make_model.CALLED_OUT_PARTS}
        parts["knee_left"] = knee
        yaw = [{"pixel_accuracy": frontal, "mean_class_accuracy": frontal - 0.1, "per_part": parts}]
        return {"overall": {"pixel_accuracy": 0.6, "pixels": 1234}, "by_yaw": yaw, "images": 3}

    md = make_model.generalization_markdown(result(0.75, 0.40), result(0.61, 0.22),
                                            {"garments": ["dress"], "min_stature_m": 1.85, "pose_set": "s.npz"})
    assert "| frontal (abs yaw < 30 deg) pixel accuracy | 0.750 | 0.610 |" in md
    assert "| frontal knee_left | 0.400 | 0.220 |" in md
    assert "dress" in md and "1.85 m" in md and "s.npz" in md


def test_derive_poses_command(tmp_path, capsys):
    from synth import cli

    out = tmp_path / "set.npz"
    assert cli.main(["derive-poses", str(DATA), "--out", str(out), "--step", "1", "--exclude-subject", "131"]) == 0
    ps = poseset.load_pose_set(str(out))
    # tests/data: two 4-frame clips, all inside the limits, each frame also mirrored
    assert len(ps) == 16 and ps.mirrored.sum() == 8 and set(ps.clips) == {"cmu_style.bvh", "mixamo_style.bvh"}
    assert "derive-poses" in capsys.readouterr().out
    assert cli.main(["derive-poses", str(DATA), "--out", str(tmp_path / "none.npz"), "--only-subject", "131"]) == 2
    assert "no BVH files left" in capsys.readouterr().err and not (tmp_path / "none.npz").exists()
