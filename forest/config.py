"""Configuration of the forest stage: one TOML file drives ``forest train``,
``forest eval`` and ``forest make-model`` (``configs/forest/default.toml``).

Tables: ``[features]`` (candidate offsets), ``[sampling]`` (training
pixels), ``[learner]`` (the scikit-learn forest), ``[eval]``, and ``[data]``
(what ``make-model`` generates with synth).
"""

from __future__ import annotations

from dataclasses import dataclass

from depthskel.config import option
from depthskel.errors import ConfigError, bad_value
from depthskel.joints import JOINT_NAMES
from depthskel.seeds import HELDOUT_SEED_MIN, TRAINING_SEED_LIMIT
from forest.built_views import FACING_ERROR_DEG
from forest.features import SHOTTON_MAX_OFFSET
from forest.model import LEAF_DTYPES, LEARNERS
from forest.smoothing import DEPTH_TOLERANCE_M, RADIUS_M


@dataclass
class FeatureConfig:
    pool_size: int = option(
        500, "candidate feature offsets (u, v) drawn once; columns of the training matrix", lo=1, hi=20000
    )
    max_offset: float = option(
        SHOTTON_MAX_OFFSET, "radius of the disc u and v are drawn from, pixel-metres (Shotton: ~129)", lo=1.0, hi=1000.0
    )
    unary_fraction: float = option(
        0.25, "fraction of features with v = 0 (compare against the pixel itself)", lo=0.0, hi=1.0
    )
    seed: int = option(7, "seed of the offset draw", lo=0)


@dataclass
class SamplingConfig:
    pixels_per_image: int = option(2000, "training pixels drawn from each image's foreground", lo=1, hi=1_000_000)
    balance: float = option(
        0.5,
        "part balancing exponent a: a pixel of part p is drawn with weight count_p**-a "
        "(0 uniform over pixels, 1 equal per part)",
        lo=0.0,
        hi=1.0,
    )
    holdout_fraction: float = option(
        0.1, "fraction of bodies held out from training to report accuracy", lo=0.0, hi=0.5
    )
    max_abs_yaw_deg: float = option(
        180.0,
        "train only on images whose person |yaw| to the camera is at most this, degrees (180 = all)",
        lo=0.0,
        hi=180.0,
    )
    max_samples: int = option(3_000_000, "cap on training rows (memory: rows x pool_size x 4 bytes)", lo=1)
    seed: int = option(11, "seed of the pixel draw and the held-out split", lo=0)


@dataclass
class LearnerConfig:
    kind: str = option("extra", "extra = ExtraTrees (random thresholds), random = RandomForest", choices=LEARNERS)
    n_trees: int = option(3, "trees in the forest", lo=1, hi=64)
    max_depth: int = option(20, "maximum tree depth (the ONNX graph runs this many levels)", lo=1, hi=40)
    max_features: int = option(100, "candidate features tried per split", lo=1, hi=20000)
    min_samples_leaf: int = option(20, "smallest leaf, samples (bounds the model size)", lo=1)
    bootstrap: bool = option(False, "bootstrap the rows of each tree")
    leaf_dtype: str = option("float16", "storage of the leaf part distributions", choices=LEAF_DTYPES)
    seed: int = option(13, "random_state of the forest", lo=0)


@dataclass
class EvalConfig:
    max_pixels_per_image: int = option(
        0, "foreground pixels scored per image; 0 = all of them", lo=0, hi=10_000_000
    )
    threads: int = option(0, "onnxruntime threads for evaluation; 0 = all cores", lo=0, hi=256)
    smooth_radius_m: float = option(
        RADIUS_M, "metres: each pixel's part probabilities are averaged over the classified pixels within this "
        "on the body (forest.smoothing, as the runtime classifies); the report gives the forest's own figures "
        "beside them; 0 = the forest alone", lo=0.0, hi=0.5)
    smooth_depth_tolerance_m: float = option(
        DEPTH_TOLERANCE_M, "metres: neighbours farther in depth than this from the pixel are not averaged",
        lo=0.0, hi=1.0)


@dataclass
class DataConfig:
    synth_config: str = option(
        "configs/synth/default.toml", "synth config for make-model (relative to the working directory)"
    )
    train_images: int = option(16000, "training images make-model generates", lo=1)
    train_seed: int = option(1000, "root seed of the training images", lo=0)
    train_frontal_fraction: float = option(
        0.85,
        "synth views.frontal_fraction for the training images only (the runtime classifies frontalised "
        "views); the held-out images keep the synth config's own value so every yaw bin is scored",
        lo=0.0,
        hi=1.0,
    )
    heldout_images: int = option(600, "held-out images make-model generates (other bodies and poses)", lo=1)
    heldout_seed: int = option(HELDOUT_SEED_MIN, "root seed of the held-out images (disjoint from train_seed; synth "
                               f"accepts 0..{TRAINING_SEED_LIMIT - 1})", lo=0)
    leftout_images: int = option(500, "left-out images make-model generates: the body family and motions kept out of "
                                 "training (0 = none)", lo=0)
    leftout_seed: int = option(HELDOUT_SEED_MIN + 100_000, "root seed of the left-out images (disjoint from the "
                               "other two)", lo=0)
    leftout_pose_set: str = option("synth/data/cmu131_poses.npz",
                                   "pose set of the left-out motions (synth derive-poses; relative to the "
                                   "working directory); empty = synth's own pose sources")
    leftout_pose_set_fraction: float = option(1.0, "share of left-out poses taken from leftout_pose_set", lo=0.0,
                                              hi=1.0)
    workers: int = option(2, "parallel synth workers", lo=1, hi=256)
    built_views_images: int = option(
        0, "training images (the training set's first shards) also rebuilt as the runtime builds its virtual view "
        "(forest.built_views: its cloud stride, voxel grid, frontal camera and hole filling) and trained on beside "
        "the rendered ones; images that see the back are left out; 0 = none", lo=0)
    built_views_facing_error_deg: float = option(
        FACING_ERROR_DEG, "degrees: standard deviation of the error added to the true facing of those rebuilt "
        "views (the runtime's facing is an estimate)", lo=0.0, hi=45.0)
    extra_images: int = option(
        0, "training images posed only from data.extra_pose_set or, without one, only by the sampler's "
        "data.extra_kinds, rendered like the training images into WORK/train_extra and trained on beside them: "
        "the poses the training mix lacks; 0 = none", lo=0)
    extra_kinds: list[str] = option(
        [], "synth pose kinds of those images when data.extra_pose_set is empty (synth.pose.POSE_KINDS, e.g. "
        "touch: hands resting on the body)")
    extra_pose_set: str = option(
        "", "pose set (synth derive-poses) every one of those images is posed from, e.g. motion capture of "
        "subjects the main pose set lacks (relative to the working directory); empty = the sampler's "
        "data.extra_kinds")
    extra_seed: int = option(900_000, "root seed of those images (disjoint from the other sets)", lo=0)
    fused_views_images: int = option(
        0, "training images rendered as a synthetic camera network, data.fused_views_cameras[1] views of every "
        "pose at every yaw (synth bodies.views_per_pose, views.frontal_fraction 0), into WORK/train_network, and "
        "fused as the runtime fuses a person's cameras into WORK/train_fused (forest.built_views."
        "build_fused_shard), trained on beside the others: the fused virtual view of several cameras; 0 = none",
        lo=0)
    fused_views_cameras: list[int] = option(
        [2, 4], "fewest and most cameras of one fused view (the number drawn uniformly per view)")
    fused_views_per_pose: int = option(2, "fused views made of each pose (random subsets of its views)", lo=1,
                                       hi=16)
    fused_views_seed: int = option(450_000, "root seed of those images (a training seed, below "
                                   "depthskel.seeds.HELDOUT_SEED_MIN, disjoint from the other sets)", lo=0)


@dataclass
class FrontBackConfig:
    """The front/back classifier of one camera's depth of a person (forest/frontback.py), made by make-model."""

    images: int = option(4000, "images of every yaw (synth views.frontal_fraction 0) generated for it into "
                         "WORK/frontback and trained on beside the votes' back-view images (WORK/votes_back); "
                         "0: no classifier", lo=0)
    seed: int = option(3100, "root seed of those images", lo=0)
    train_front_keep: float = option(0.08, "share of the training set's (WORK/train) front views also trained on, "
                                     "with all its back views (it is mostly frontal: 0.08 about balances them); "
                                     "held-out accuracy 0.86 -> 0.89 with them", lo=0.0, hi=1.0)
    max_iter: int = option(400, "boosting iterations (trees) of the HistGradientBoostingClassifier", lo=1)
    learning_rate: float = option(0.1, "its learning rate", lo=1e-4, hi=1.0)
    random_state: int = option(0, "its random_state")


@dataclass
class VotesConfig:
    """Offset joint votes stored in the leaves (forest/votes.py), learnt after the fit by make-model."""

    images: int = option(1200, "training images whose pixels are pushed through the trees (0: none, no votes)",
                         lo=0)
    pixels_per_image: int = option(800, "training pixels drawn per image (every part alike)", lo=1)
    seed: int = option(0, "seed of the pixel draw")
    mirror_images: int = option(1600, "images of every yaw (synth views.frontal_fraction 0) generated for the "
                                "mirrored back views' tables, of which the back views (about half) are used; 0: "
                                "the training images' back views (77 of 1200 see the back)", lo=0)
    mirror_seed: int = option(3000, "root seed of those images", lo=0)
    built_joints: list[str] = option(
        [], "joints whose front tables are learnt from the training images rebuilt as the runtime's views "
        "(data.built_views_images, the same number of images) instead of the rendered ones; names of "
        "depthskel.joints", choices=JOINT_NAMES)
    built_source: str = option(
        "built", "which rebuilt views teach votes.built_joints: built = one camera's (WORK/train_built), fused = "
        "the synthetic camera network's fused views (WORK/train_fused, data.fused_views_images)",
        choices=("built", "fused"))


@dataclass
class ForestConfig:
    features: FeatureConfig = option(FeatureConfig(), "candidate feature offsets")
    sampling: SamplingConfig = option(SamplingConfig(), "training pixels")
    learner: LearnerConfig = option(LearnerConfig(), "the forest")
    votes: VotesConfig = option(VotesConfig(), "offset joint votes in the leaves")
    eval: EvalConfig = option(EvalConfig(), "evaluation")
    data: DataConfig = option(DataConfig(), "data generated by make-model")
    frontback: FrontBackConfig = option(FrontBackConfig(), "the front/back classifier make-model writes beside the "
                                        "model (frontback.onnx)")

    def validate(self, where: str) -> None:
        if self.learner.max_features > self.features.pool_size:
            raise ConfigError(
                bad_value(
                    where,
                    "learner.max_features",
                    self.learner.max_features,
                    f"at most features.pool_size ({self.features.pool_size})",
                )
            )
        if self.data.extra_images and not (self.data.extra_kinds or self.data.extra_pose_set):
            raise ConfigError(bad_value(where, "data.extra_kinds", self.data.extra_kinds,
                                        "the synth pose kinds of the data.extra_images images (synth.pose.POSE_KINDS) "
                                        "or a data.extra_pose_set"))
        cams = self.data.fused_views_cameras
        if len(cams) != 2 or not 1 <= cams[0] <= cams[1] <= 16:
            raise ConfigError(bad_value(where, "data.fused_views_cameras", cams,
                                        "[fewest, most] with 1 <= fewest <= most <= 16"))
        if self.votes.built_source == "fused" and self.votes.built_joints and not self.data.fused_views_images:
            raise ConfigError(bad_value(where, "votes.built_source", self.votes.built_source,
                                        "'built', or data.fused_views_images > 0 (the fused views it names)"))
        if self.data.leftout_images and self.data.leftout_seed in (self.data.train_seed, self.data.heldout_seed):
            raise ConfigError(bad_value(where, "data.leftout_seed", self.data.leftout_seed,
                                        "a seed different from data.train_seed and data.heldout_seed"))
        if self.data.train_seed == self.data.heldout_seed:
            raise ConfigError(
                bad_value(where, "data.heldout_seed", self.data.heldout_seed, "a seed different from data.train_seed")
            )
