"""Stage 4: frontalization (section 3.4 of the paper) and the virtual camera's pose.

The principal axes of the person's torso points projected on the floor give
the shoulder line; the person faces one of the two horizontal directions
perpendicular to it. Rather than rotating the cloud, the virtual camera is
placed in front of the person along the chosen facing direction (at the
training view's distance and height, pitched down like it), which is the same
rotation about z seen from the other side: the virtual camera's pose
``world_from_virtual`` brings joints back, its inverse (taken where the view
is rendered) maps the cloud into the frontal view.

The paper leaves the 180-degree ambiguity open. Here (see RUNTIME.md) a new
track takes the ``birth_facing`` rule: by default ('auto') classify both
candidates and keep the one the forest is surer of ('forest') when one
camera sees the person, and the side the feet point to ('feet'; the
reference camera's side when the feet are not seen) when the cloud is fused
from several; 'camera' takes the side facing the reference camera. From
then on the track carries its heading: each frame it turns toward the
candidate nearest it, by at most ``max_turn_rate_deg`` per second
(:func:`turn_toward`), so a person turning round is followed through every
angle and a shoulder line that swings for a frame (arms raised, a poor
view) cannot flip it. The heading flips only on evidence gathered over
time (:func:`front_evidence`): walking faster than ``walking_speed``
straight backwards (within :data:`WALK_AGREEMENT_DEG`) or, when not walking
along the facing axis, feet pointing backwards (seen by at least
``feet_min_cameras`` cameras), count against it; walking forwards or feet
pointing forwards count for it. Once the evidence against adds up to ``flip_s`` seconds, the
front was wrong and is turned round, unless walking did not call for it and
the forest, shown both candidate views, is surer of the carried front
(``confirm_flip``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from depthskel.camera import is_reflection, world_from_camera_look_at
from depthskel.errors import check_shape

FOOT_HEIGHT = 0.12
"""metres: points below this are feet for the 'feet' rule."""
SHIN_BAND = (0.2, 0.4)
"""metres: heights of the shins the feet are compared against."""
MIN_RULE_POINTS = 5
"""Fewest points of the feet or the shins for the 'feet' rule to decide."""
TORSO_RADIUS = 0.3
"""metres: only torso-band points this close to their median (on the floor plane) set
the shoulder line; arms reaching forward or sideways would turn it. On the fused clouds
of three suite recordings the share of frames with arm motions whose axis is more than
30 degrees off fell from 9 % to 2 % (mean error 11.5 -> 8.5 degrees)."""
WALK_AGREEMENT_DEG = 45.0
"""degrees: a walking direction this close to a facing candidate points along it;
walking sideways (the shoulder line along the path) decides nothing."""


@dataclass
class Frontal:
    """Result of frontalization.

    Attributes
    ----------
    facing : (2,) float64
        Unit horizontal direction the person faces, world frame.
    centre : (2,) float64, metres
        Floor position the virtual camera looks at.
    world_from_virtual : (4, 4) float64
        Pose of the virtual camera (OpenCV convention).
    """

    facing: np.ndarray
    centre: np.ndarray
    world_from_virtual: np.ndarray

    @property
    def mirrored(self) -> bool:
        """Whether this is a mirrored back view (``world_from_virtual`` a reflection)."""
        return is_reflection(self.world_from_virtual)

    @property
    def side(self) -> np.ndarray:
        """(2,) float64: the person's side the virtual camera stands on (``-facing`` for a mirrored back view)."""
        return -self.facing if self.mirrored else self.facing

    @property
    def yaw_deg(self) -> float:
        """Facing direction as an angle about z, degrees in (-180, 180]."""
        return float(np.degrees(np.arctan2(self.facing[1], self.facing[0])))


def facing_candidates(cloud: np.ndarray, torso_band: tuple[float, float] = (0.45, 0.8)) -> np.ndarray:
    """The two directions perpendicular to the shoulder line.

    Parameters
    ----------
    cloud : (m, 3) float, metres, world frame, floor at z = 0
    torso_band : (2,) float
        Fractions of the cloud's height whose points define the shoulder
        line (the torso with the arms beside it; legs and head excluded),
        within :data:`TORSO_RADIUS` of their median.

    Returns
    -------
    candidates : (2, 2) float64
        Unit facing directions, the second the opposite of the first.
    """
    check_shape("cloud", cloud, (None, 3))
    top = cloud[:, 2].max()
    sel = (cloud[:, 2] >= torso_band[0] * top) & (cloud[:, 2] <= torso_band[1] * top)
    xy = cloud[sel, :2] if sel.sum() >= 3 else cloud[:, :2]
    near = np.linalg.norm(xy - np.median(xy, axis=0), axis=1) <= TORSO_RADIUS
    if near.sum() >= 3:
        xy = xy[near]
    xy = xy - xy.mean(axis=0)
    _, _, vt = np.linalg.svd(xy, full_matrices=False)
    major = vt[0]
    front = np.array([-major[1], major[0]])
    return np.stack([front, -front])


def choose_by_heading(candidates: np.ndarray, heading: np.ndarray) -> int:
    """Index of the candidate nearest a carried heading or walking direction (2,)."""
    return int(np.argmax(candidates @ np.asarray(heading, dtype=np.float64)))


def turn_toward(heading: np.ndarray, target: np.ndarray, max_angle_rad: float) -> np.ndarray:
    """A unit heading (2,) turned toward ``target`` (2,) by at most ``max_angle_rad``.

    Parameters
    ----------
    heading, target : (2,) float, horizontal directions (any length > 0)
    max_angle_rad : float, radians, >= 0

    Returns
    -------
    (2,) float64, unit
    """
    h = np.asarray(heading, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    a_h, a_t = np.arctan2(h[1], h[0]), np.arctan2(t[1], t[0])
    delta = (a_t - a_h + np.pi) % (2 * np.pi) - np.pi
    a = a_h + np.clip(delta, -max_angle_rad, max_angle_rad)
    return np.array([np.cos(a), np.sin(a)])


def walking_vote(heading: np.ndarray, velocity: np.ndarray, min_speed: float) -> int:
    """How a floor velocity (2,), metres/second, bears on a heading (2,).

    Returns
    -------
    int
        -1 when the speed exceeds ``min_speed`` and the direction of travel is
        within :data:`WALK_AGREEMENT_DEG` of the reverse of ``heading``
        (walking backwards), +1 within that angle of ``heading`` itself,
        0 otherwise (standing, slow, or walking sideways).
    """
    v = np.asarray(velocity, dtype=np.float64)
    speed = float(np.linalg.norm(v))
    if speed <= min_speed:
        return 0
    h = np.asarray(heading, dtype=np.float64)
    c = float((h / np.linalg.norm(h)) @ (v / speed))
    limit = np.cos(np.radians(WALK_AGREEMENT_DEG))
    return 1 if c > limit else -1 if c < -limit else 0


def front_evidence(walking: int, feet: int | None) -> int:
    """One frame's evidence for (+1) or against (-1) a carried heading, 0 for none.

    Walking along the facing axis decides (people walk forwards); otherwise
    the feet rule does (+1 when the feet point along the heading, -1 when
    they point back, ``None``: feet not seen).
    """
    if walking:
        return walking
    return 0 if feet is None else feet


def choose_by_feet(cloud: np.ndarray, candidates: np.ndarray) -> int | None:
    """Index of the candidate the feet point to, None if the feet are not seen.

    Feet stick out in front of the shins: the mean of the points below
    :data:`FOOT_HEIGHT` lies ahead of the mean of the shin points.
    """
    check_shape("cloud", cloud, (None, 3))
    feet = cloud[cloud[:, 2] < FOOT_HEIGHT, :2]
    shins = cloud[(cloud[:, 2] >= SHIN_BAND[0]) & (cloud[:, 2] < SHIN_BAND[1]), :2]
    if len(feet) < MIN_RULE_POINTS or len(shins) < MIN_RULE_POINTS:
        return None
    ahead = feet.mean(axis=0) - shins.mean(axis=0)
    return int(np.argmax(candidates @ ahead))


def choose_by_camera(candidates: np.ndarray, centre: np.ndarray, camera_xy: np.ndarray) -> int:
    """Index of the candidate facing a camera at floor position ``camera_xy``."""
    return choose_by_heading(candidates, np.asarray(camera_xy, dtype=np.float64) - centre)


def choose_by_confidence(scores: np.ndarray) -> int:
    """Index of the candidate whose classification is surer (larger mean max-probability)."""
    return int(np.argmax(scores))


def forest_prefers(scores, index: int, margin: float) -> bool:
    """Whether the forest is surer of candidate ``index`` than of the other by at least ``margin``.

    Parameters
    ----------
    scores : (2,) float, mean max-probability of each candidate's classified view
    index : int, 0 or 1
    margin : float
    """
    scores = np.asarray(scores, dtype=np.float64)
    return bool(scores[index] - scores[1 - index] >= margin)


def virtual_pose(centre: np.ndarray, facing: np.ndarray, view: dict) -> np.ndarray:
    """Pose of the virtual camera in front of a person.

    Parameters
    ----------
    centre : (2,) float, metres, floor position of the person
    facing : (2,) float, unit direction the person faces
    view : dict
        ``distance_m`` (horizontal distance), ``camera_height_m`` and
        ``pitch_deg`` (positive looks down) of the forest's training view.

    Returns
    -------
    world_from_virtual : (4, 4) float64
    """
    facing = np.asarray(facing, dtype=np.float64)
    facing = facing / np.linalg.norm(facing)
    pitch = np.radians(view["pitch_deg"])
    pos = np.array([*(np.asarray(centre) + view["distance_m"] * facing), view["camera_height_m"]])
    forward = np.array([-facing[0] * np.cos(pitch), -facing[1] * np.cos(pitch), -np.sin(pitch)])
    return world_from_camera_look_at(pos, pos + forward)


MIRROR_X = np.diag([-1.0, 1.0, 1.0, 1.0])
"""The reflection x -> -x of a camera frame: ``world_from_back @ MIRROR_X`` is the mirrored back view."""


def seen_from_back(facing: np.ndarray, centre: np.ndarray, camera_xy: np.ndarray) -> bool:
    """Whether every camera that sees a person stands behind the person's shoulder line.

    Such a person is seen only from the back: no camera sees any of the
    front. (Choosing the back view also when a camera behind is merely
    nearer the facing axis than the best camera in front was measured worse
    on the multi-camera suite recordings: 92.6 against 88.9 mm mean joint
    error over eight of them; see RUNTIME.md.)

    Parameters
    ----------
    facing : (2,) float, unit direction the person faces
    centre : (2,) float, metres, floor position of the person
    camera_xy : (k, 2) float, metres, floor positions of the cameras that see the person

    Returns
    -------
    bool (False for no cameras)

    Examples
    --------
    >>> seen_from_back(np.array([1.0, 0.0]), np.zeros(2), np.array([[-3.0, 0.5]]))
    True
    >>> seen_from_back(np.array([1.0, 0.0]), np.zeros(2), np.array([[-3.0, 0.5], [0.5, 3.0]]))
    False
    """
    check_shape("camera_xy", camera_xy, (None, 2))
    d = np.asarray(camera_xy, dtype=np.float64) - np.asarray(centre, dtype=np.float64)
    if not len(d):
        return False
    return bool((d @ np.asarray(facing, dtype=np.float64)).max() < 0)


def candidates_mirror_each_other(candidates: np.ndarray, centre: np.ndarray, camera_xy: np.ndarray | None) -> bool:
    """Whether the two facing candidates' views are mirror images of one surface (no front/back evidence).

    When every camera that sees the person stands on one side of the shoulder line, one candidate puts them in
    front (the frontal view) and the other behind (the mirrored back view, :func:`frontalize`): both virtual
    cameras stand on the cameras' side and render the same points, one view reflected. The forest, trained on
    left-right mirrored poses as well, is about as sure of either: over 15 one-camera runs of the suite's
    recordings its surer view was the true front in 25-80 % of the comparisons (about half overall), and on
    cameras_4 a recheck that happened to clear ``forest_margin`` turned a right facing round for two seconds
    (surfaces renderer). Without the mirrored back view (``camera_xy`` None) the two views differ (a back from
    inside against a front).

    Parameters
    ----------
    candidates : (2, 2) float, the two unit facing directions (:func:`facing_candidates`)
    centre : (2,) float, metres, floor position of the person
    camera_xy : (k, 2) float, metres, floor positions of the cameras that see the person, or None

    Returns
    -------
    bool

    Examples
    --------
    >>> cands = np.array([[1.0, 0.0], [-1.0, 0.0]])
    >>> candidates_mirror_each_other(cands, np.zeros(2), np.array([[3.0, 0.5]]))
    True
    >>> candidates_mirror_each_other(cands, np.zeros(2), np.array([[3.0, 0.5], [-3.0, 0.0]]))
    False
    """
    check_shape("candidates", candidates, (2, 2))
    if camera_xy is None:
        return False
    return seen_from_back(candidates[0], centre, camera_xy) != seen_from_back(candidates[1], centre, camera_xy)


def frontalize(cloud: np.ndarray, facing: np.ndarray, view: dict, camera_xy: np.ndarray | None = None) -> Frontal:
    """The frontal view of a person facing ``facing`` (2,), looking at the cloud's floor centre.

    With ``camera_xy`` (the floor positions of the cameras that see the
    person) and those cameras seeing the back (:func:`seen_from_back`), the
    view is the *mirrored back view*: the virtual camera stands behind the
    person and its frame is reflected (x -> -x, :data:`MIRROR_X`). Seen from
    behind and mirrored, a back has the relief of a front and the person's
    left on the image's right, as in a frontal view, so the forest (trained
    on real views) labels it as one, the offsets point into the body, and
    ``world_from_virtual`` (then a reflection, determinant -1) takes every
    pixel, vote and joint back to the world unmirrored. The frontal view of
    a back would show its surface from inside, relief inverted, a view no
    training image has.
    """
    check_shape("cloud", cloud, (None, 3))
    centre = cloud[:, :2].mean(axis=0)
    facing = np.asarray(facing, dtype=np.float64)
    if camera_xy is not None and seen_from_back(facing, centre, camera_xy):
        return Frontal(facing, centre, virtual_pose(centre, -facing, view) @ MIRROR_X)
    return Frontal(facing, centre, virtual_pose(centre, facing, view))


UPRIGHT_FRACTION = 0.9
"""The feet vote only while the person stands at least this fraction of the tallest height seen on the track:
crouching (knees ahead of the feet, shins slanted) turned the feet rule round on the cameras_3/4 suite
recordings and flipped the front for 8 frames."""


@dataclass
class FacingDecision:
    """What :func:`decide_facing` chose for one person in one frame.

    Attributes
    ----------
    facing : (2,) float64, unit direction the person faces, world frame
    against_s : float, seconds of evidence against the heading carried on
    forest_choice : int or None
        Index into the candidates when the decision classified them (birth
        or recheck with the forest): the caller may reuse that classification.
    """

    facing: np.ndarray
    against_s: float
    forest_choice: int | None = None


def frontback_vote(p_carried: float, margin: float) -> int:
    """One frame's vote of the front/back classifier on a carried heading whose probability of being the
    true front is ``p_carried``: +1 for it, -1 against, 0 when within ``margin`` of a coin flip.

    >>> frontback_vote(0.9, 0.25), frontback_vote(0.1, 0.25), frontback_vote(0.6, 0.25)
    (1, -1, 0)
    """
    if p_carried >= 0.5 + margin:
        return 1
    return -1 if p_carried <= 0.5 - margin else 0


def _mirror_and_front(cands, cloud, seen_by, front_probability, recheck: bool) -> tuple[bool | None, np.ndarray | None]:
    """Whether the candidate views are mirror images (None when nothing would ask: no classifier, no recheck),
    and then the front/back classifier's (2,) probabilities that each candidate is the true front (None: no
    classifier, no crop, or not mirror images)."""
    if front_probability is None and not recheck:
        return None, None
    if not candidates_mirror_each_other(cands, cloud[:, :2].mean(axis=0), seen_by):
        return False, None
    p = None if front_probability is None else front_probability(cands)
    return True, None if p is None else np.asarray(p, dtype=np.float64)


def _flip_refused(config, cands, k: int, walking: int, forest_scores, scores, p_front) -> bool:
    """Whether a flip the evidence calls for is refused: by the front/back classifier where it speaks (mirror
    images), else (``confirm_flip``, unless walking backwards called for it) by the forest's two views when they
    are surer of the carried front by ``forest_margin``."""
    if p_front is not None:  # the classifier of the cameras' crops, not the forest of mirror images
        return bool(p_front[k] >= 0.5)
    if not (config.confirm_flip and walking >= 0 and forest_scores is not None):
        return False
    # the feet (or rechecks) said back, the forest's two views say front: keep it, start afresh
    return forest_prefers(forest_scores(cands) if scores is None else scores, k, config.forest_margin)


def decide_facing(cloud: np.ndarray, n_cameras: int, centre: np.ndarray, reference_xy: np.ndarray,
                  heading: np.ndarray | None, against_s: float, velocity: np.ndarray, hits: int,
                  standing_height: float, dt: float, config, forest_scores=None,
                  recheck: bool = False, *, seen_by: np.ndarray | None = None,
                  front_probability=None) -> FacingDecision:
    """The front/back policy of one person in one frame (stage 4's decision, the tracker only calls it).

    - Frontalization off: the side facing the reference camera.
    - A new track (``heading`` None) takes ``config.birth_facing``: 'auto'
      is 'forest' for a person seen by one camera and 'feet' for a fused
      one; 'forest' classifies both candidate views (``forest_scores``) and
      keeps the surer one (when they differ by less than ``forest_margin``,
      or the views are mirror images: the feet, else the side facing the
      reference camera).
    - A carried heading turns toward the nearer candidate at most
      ``max_turn_rate_deg`` x ``dt`` and flips only on evidence summed over
      ``flip_s``: walking along the facing axis, the feet while upright
      (:data:`UPRIGHT_FRACTION`; from ``feet_min_cameras`` cameras), and,
      when ``recheck`` is set (every ``recheck_s`` for people seen by one
      camera) and the views are not mirror images, the forest's
      comparison of both views, so that a wrong facing of someone standing
      still does not persist. A flip the evidence calls for is still put to
      the forest (``confirm_flip``) unless the views are mirror images and
      the front/back classifier speaks (below): there it can only delay a
      flip.
    - Where the views are mirror images, the front/back classifier of the
      cameras' own depth (``front_probability``, forest/frontback.py)
      votes on a carried heading every frame while it is surer than
      ``frontback_margin``, and a flip it called for is confirmed by it
      rather than by the forest. It does not choose at birth: one frame of
      it is wrong too often (summed over ``flip_s`` it is not).

    Parameters
    ----------
    cloud : (m, 3) float, metres, world frame: the person's fused cloud
    n_cameras : int, cameras that see the person
    centre : (2,) float, metres: floor position
    reference_xy : (2,) float, metres: floor position of the reference camera
    heading : (2,) float or None: the track's carried heading
    against_s : float, seconds of evidence against ``heading`` so far
    velocity : (2,) float, metres/second: the track's floor velocity
    hits : int, frames the track has been seen
    standing_height : float, metres: tallest height seen on the track
    dt : float, seconds since the last frame
    config : runtime.config.FrontalizeConfig
    forest_scores : callable, optional
        ``forest_scores(candidates) -> (2,) scores`` (mean max-probability
        of the classified candidate views); needed by the 'forest' rules.
    recheck : bool
        Let the forest vote on a carried heading this frame.
    seen_by : (k, 2) float, metres, optional
        Floor positions of the cameras that see the person, given when the
        mirrored back view is on. Where the two candidate views are then one
        view and its mirror image (:func:`candidates_mirror_each_other`),
        the forest's comparison is no evidence of front or back: it neither
        chooses at birth nor votes at a recheck.
    front_probability : callable, optional
        ``front_probability(candidates) -> (2,) probabilities or None``: that
        each candidate is the person's true front, from the front/back
        classifier of the cameras' crops (None: no crop to classify).

    Returns
    -------
    FacingDecision
    """
    centre = np.asarray(centre, dtype=np.float64)
    if not config.enabled:
        d = np.asarray(reference_xy, dtype=np.float64) - centre
        return FacingDecision(d / max(np.linalg.norm(d), 1e-9), 0.0)
    cands = facing_candidates(cloud, tuple(config.torso_band))
    # whether the two views are mirror images is asked only where the forest would decide, not every frame
    if heading is not None:
        k = choose_by_heading(cands, heading)
        nearest = cands[k]
        walking = walking_vote(nearest, velocity, config.walking_speed) if hits > 2 else 0
        upright = float(cloud[:, 2].max()) >= UPRIGHT_FRACTION * standing_height
        feet = None
        if not walking and n_cameras >= config.feet_min_cameras and upright:
            side = choose_by_feet(cloud, cands)
            feet = None if side is None else (1 if side == k else -1)
        vote = front_evidence(walking, feet)
        forest_choice, scores = None, None
        mirror, p_front = (None, None) if vote else _mirror_and_front(cands, cloud, seen_by, front_probability,
                                                                       recheck)
        if p_front is not None:
            vote = frontback_vote(p_front[k], config.frontback_margin)
        if (not vote and p_front is None and recheck and forest_scores is not None and not mirror):
            scores = np.asarray(forest_scores(cands), dtype=np.float64)
            if abs(scores[0] - scores[1]) >= config.forest_margin:
                forest_choice = choose_by_confidence(scores)
                # one recheck stands for the interval since the last one
                vote = 1 if forest_choice == k else -1
                against_s = max(0.0, against_s - vote * config.recheck_s)
                vote = 0
        against_s = max(0.0, against_s - vote * dt)
        turned = turn_toward(heading, nearest, np.radians(config.max_turn_rate_deg) * dt)
        if config.flip_s > 0 and against_s >= config.flip_s:
            keep = _flip_refused(config, cands, k, walking, forest_scores, scores, p_front)
            return FacingDecision(turned if keep else -nearest, 0.0)
        return FacingDecision(turned, against_s)
    birth = config.birth_facing
    if birth == "auto":
        birth = "forest" if n_cameras == 1 and forest_scores is not None else "feet"
    if birth == "feet":
        k = choose_by_feet(cloud, cands)
        return FacingDecision(cands[k if k is not None else choose_by_camera(cands, centre, reference_xy)], 0.0)
    if birth == "camera" or forest_scores is None:
        return FacingDecision(cands[choose_by_camera(cands, centre, reference_xy)], 0.0)
    mirror_images = candidates_mirror_each_other(cands, cloud[:, :2].mean(axis=0), seen_by)
    scores = None if mirror_images else np.asarray(forest_scores(cands), dtype=np.float64)
    if scores is None or abs(scores[0] - scores[1]) < config.forest_margin:
        # no clear verdict (a view and its mirror image look alike to the forest): the feet, else the camera
        k = choose_by_feet(cloud, cands)
        k = choose_by_camera(cands, centre, reference_xy) if k is None else k
    else:
        k = choose_by_confidence(scores)
    return FacingDecision(cands[k], 0.0, forest_choice=None if scores is None else k)
