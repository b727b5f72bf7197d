"""BVH parsing, name mapping and retargeting onto the procedural skeleton."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from depthskel.errors import DataError
from synth import skeleton as sk
from synth.bvh import _channel_rotations, _Joint, load_bvh, load_bvh_dir, map_joint_name, parse_bvh
from synth.pose import rot_x, rot_y, rot_z

DATA = Path(__file__).parent / "data"
FILES = ["cmu_style.bvh", "mixamo_style.bvh"]
# frames written in both files: 0 T-pose, 1 left arm raised straight up (LeftArm
# +90 about the file's z), 2 left hip flexed 30 deg and left knee bent 60 deg,
# 3 the whole body yawed +90 deg about the file's up axis and moved to its left


@pytest.fixture(scope="module")
def skeleton():
    from synth.body import BodyShape

    return sk.rest_skeleton(BodyShape())


def _joints(skel, pose):
    G = sk.forward_kinematics(skel.offsets, pose.local_rotations(), root_rotation=rot_z(pose.heading_rad))
    return G[:, :3, 3]


@pytest.mark.parametrize("name", FILES)
def test_header_and_name_mapping(name):
    motion = load_bvh(DATA / name)
    assert motion.n_frames == 4 and abs(motion.fps - 30.0) < 1e-3
    mapped = set(motion.mapping.values())
    for joint in ("pelvis", "spine_lower", "spine_upper", "chest", "neck_base", "head", "shoulder_l",
                  "elbow_r", "wrist_l", "hip_r", "knee_l", "ankle_r", "toe_l"):
        assert joint in mapped


@pytest.mark.parametrize("name", FILES)
def test_mapped_poses_move_the_right_limbs(name, skeleton):
    motion = load_bvh(DATA / name)
    idx = sk.INDEX
    t_pose = _joints(skeleton, motion.pose(0))
    # T-pose: the left wrist straight out to the body's left at shoulder height
    arm = t_pose[idx["wrist_l"]] - t_pose[idx["shoulder_l"]]
    assert arm[1] > 0.45 and abs(arm[2]) < 0.02 and abs(arm[0]) < 0.02
    assert t_pose[idx["wrist_r"], 1] < -0.45
    raised = _joints(skeleton, motion.pose(1))
    arm = raised[idx["wrist_l"]] - raised[idx["shoulder_l"]]
    assert arm[2] > 0.5 and abs(arm[1]) < 0.03  # straight up, still on the left shoulder
    assert raised[idx["shoulder_l"], 1] > 0.1
    assert np.allclose(raised[idx["wrist_r"]], t_pose[idx["wrist_r"]], atol=1e-9)  # right arm untouched
    bent = _joints(skeleton, motion.pose(2))
    thigh = bent[idx["knee_l"]] - bent[idx["hip_l"]]
    shin = bent[idx["ankle_l"]] - bent[idx["knee_l"]]
    # hip flexion 30 deg: knee forward; knee bend 60 deg: the shin 30 deg behind vertical
    assert np.degrees(np.arctan2(thigh[0], -thigh[2])) == pytest.approx(30.0, abs=1.0)
    assert np.degrees(np.arctan2(shin[0], -shin[2])) == pytest.approx(-30.0, abs=1.0)
    assert np.allclose(bent[idx["ankle_r"]], t_pose[idx["ankle_r"]], atol=1e-9)


@pytest.mark.parametrize("name", FILES)
def test_root_yaw_and_translation_become_heading_and_position(name):
    motion = load_bvh(DATA / name)
    assert motion.pose(0).heading_rad == pytest.approx(0.0, abs=1e-9)
    turned = motion.pose(3)
    assert turned.heading_rad == pytest.approx(np.pi / 2, abs=1e-6)
    # the root moved along the file's left axis: the body's +y in the world
    dx, dy = np.subtract(turned.position_xy, motion.pose(0).position_xy)
    assert dy > 0.3 and abs(dx) < 1e-6
    # the pelvis rotation itself carries no yaw (it went into the heading)
    assert np.allclose(turned.rotations["pelvis"], np.eye(3), atol=1e-9)


def test_units_do_not_matter(tmp_path):
    """The same clip in metres instead of centimetres maps to the same pose."""
    text = (DATA / "mixamo_style.bvh").read_text().splitlines()
    out, in_motion = [], False
    for line in text:
        tok = line.split()
        if tok and tok[0] == "OFFSET":
            line = line.split("OFFSET")[0] + "OFFSET " + " ".join(f"{float(v) / 100:.6f}" for v in tok[1:])
        elif in_motion and tok and tok[0][0] in "-0123456789":
            vals = [float(v) for v in tok]
            vals[:3] = [v / 100 for v in vals[:3]]  # root positions
            line = " ".join(f"{v:.6f}" for v in vals)
        if tok and tok[0].startswith("Frame"):
            in_motion = True
        out.append(line)
    path = tmp_path / "metres.bvh"
    path.write_text("\n".join(out) + "\n")
    a, b = load_bvh(DATA / "mixamo_style.bvh"), load_bvh(path)
    assert np.allclose(a.rotations, b.rotations, atol=1e-6)
    assert np.allclose(a.position_xy, b.position_xy, atol=1e-4)


def test_channel_order_composes_left_to_right():
    joint = _Joint("j", -1, np.zeros(3), channels=["zrotation", "xrotation", "yrotation"])
    R = _channel_rotations(joint, np.array([[30.0, 40.0, 50.0]]))[0]
    expected = rot_z(np.radians(30)) @ rot_x(np.radians(40)) @ rot_y(np.radians(50))
    assert np.allclose(R, expected)
    joint = _Joint("j", -1, np.zeros(3), channels=["xposition", "yrotation", "xrotation"])
    R = _channel_rotations(joint, np.array([[5.0, 90.0, 90.0]]))[0]
    # x first maps z to -y, then the y rotation leaves -y alone (position channels are skipped)
    assert np.allclose(R @ [0, 0, 1], [0, -1, 0], atol=1e-12)
    assert np.allclose(rot_y(np.pi / 2) @ [0, 0, 1], [1, 0, 0], atol=1e-12)  # right-handed y rotation


def test_same_motion_in_another_channel_order(tmp_path):
    """Reordering the joint channels (and the values with them) changes nothing."""
    src = (DATA / "cmu_style.bvh").read_text()
    lines = src.splitlines()
    # swap every "Zrotation Yrotation Xrotation" to "Xrotation Yrotation Zrotation" and reverse the values
    joints, _, motion = parse_bvh(src, "cmu")
    new_lines = [line.replace("Zrotation Yrotation Xrotation", "Xrotation Yrotation Zrotation") for line in lines]
    start = next(i for i, line in enumerate(new_lines) if line.startswith("Frame Time")) + 1
    col, perm = 0, []
    for j in joints:
        n = len(j.channels)
        idx = list(range(col, col + n))
        if j.channels[-3:] == ["zrotation", "yrotation", "xrotation"]:
            idx = idx[: n - 3] + idx[n - 3:][::-1]
        perm += idx
        col += n
    for f in range(len(motion)):
        new_lines[start + f] = " ".join(f"{v:.4f}" for v in motion[f, perm])
    path = tmp_path / "xyz.bvh"
    path.write_text("\n".join(new_lines) + "\n")
    a, b = load_bvh(DATA / "cmu_style.bvh"), load_bvh(path)
    # single-axis frames: the order of composition does not matter, the mapping must not either
    assert np.allclose(a.rotations, b.rotations, atol=1e-9)


@pytest.mark.parametrize(
    "name, expected",
    [
        ("Hips", "pelvis"),
        ("mixamorig:LeftForeArm", "elbow_l"),
        ("left_up_leg", "hip_l"),
        ("RIGHTTOEBASE", "toe_r"),
        ("lhumerus", "shoulder_l"),
        ("RightShoulder", "clavicle_r"),
        ("Right_Hand", "wrist_r"),
        ("Neck1", None),
        ("LeftHandThumb", None),
        ("Spine1", None),
    ],
)
def test_joint_name_variants(name, expected):
    assert map_joint_name(name) == expected


def test_bad_files_name_the_file_and_line(tmp_path):
    good = (DATA / "cmu_style.bvh").read_text().splitlines()
    bad = list(good)
    bad[15] = bad[15].replace("-17.00", "abc")  # line 16: OFFSET of LeftLeg
    path = tmp_path / "bad_offset.bvh"
    path.write_text("\n".join(bad) + "\n")
    with pytest.raises(DataError, match=r"bad_offset\.bvh: line 16: expected an OFFSET number, got 'abc'"):
        load_bvh(path)
    short = good[:-1] + [" ".join(good[-1].split()[:-5])]
    path = tmp_path / "short_frame.bvh"
    path.write_text("\n".join(short) + "\n")
    with pytest.raises(DataError, match=rf"short_frame\.bvh: line {len(short)}: expected .* values"):
        load_bvh(path)
    path = tmp_path / "no_motion.bvh"
    path.write_text("\n".join(good[: good.index("MOTION")]) + "\n")
    with pytest.raises(DataError, match=r"no_motion\.bvh: line \d+: expected 'MOTION', got end of file"):
        load_bvh(path)
    path = tmp_path / "bad_channel.bvh"
    path.write_text("\n".join(good).replace("CHANNELS 3 Zrotation", "CHANNELS 3 Wrotation", 1) + "\n")
    with pytest.raises(DataError, match=r"bad_channel\.bvh: line 9: expected a channel name"):
        load_bvh(path)
    with pytest.raises(DataError, match="not found"):
        load_bvh_dir(tmp_path / "nowhere")
    with pytest.raises(DataError, match="cannot read"):
        load_bvh(tmp_path / "missing.bvh")


def test_load_dir_and_pose_a_body():
    from synth.body import BodyModel, BodyShape

    motions = load_bvh_dir(DATA)
    assert [Path(m.path).name for m in motions] == FILES
    model = BodyModel(BodyShape(hair_volume=0.0), voxel_m=0.02)
    posed = model.pose(motions[0].pose(1))
    left_hand = posed.vertices[posed.faces[posed.face_parts == 12]].reshape(-1, 3)
    # left arm raised: the left hand is the highest thing, above the head, on the body's left
    assert left_hand[:, 2].max() == pytest.approx(posed.vertices[:, 2].max())
    assert left_hand[:, 1].mean() > 0.1
