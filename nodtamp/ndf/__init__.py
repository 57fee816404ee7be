"""Neural descriptor fields: VN encoder/decoder, descriptor psi(T | P), training, ndf-optimize."""

from nodtamp.ndf.descriptor import DescriptorField, descriptor, gripper_query_points, object_query_points
from nodtamp.ndf.model import NDFConfig, NDFModel
from nodtamp.ndf.optimize import REFINERS, OptimizeResult, ndf_optimize
from nodtamp.ndf.poses import DOFS
from nodtamp.ndf.training import TrainConfig, train
from nodtamp.ndf.trajectory import (
    TRAJECTORY_MODES,
    NoMinimumError,
    OtherPoses,
    TrajectoryResult,
    adapt_trajectory,
)
from nodtamp.ndf.weights import WEIGHTS_DIR, available_categories, load_model

__all__ = [
    "DOFS",
    "REFINERS",
    "TRAJECTORY_MODES",
    "WEIGHTS_DIR",
    "DescriptorField",
    "NDFConfig",
    "NDFModel",
    "NoMinimumError",
    "OptimizeResult",
    "OtherPoses",
    "TrainConfig",
    "TrajectoryResult",
    "adapt_trajectory",
    "available_categories",
    "descriptor",
    "gripper_query_points",
    "load_model",
    "ndf_optimize",
    "object_query_points",
    "train",
]
