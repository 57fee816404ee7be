"""Neural descriptor fields: VN encoder/decoder, descriptor psi(T | P), training, ndf-optimize."""

from nodtamp.ndf.descriptor import DescriptorField, descriptor, gripper_query_points, object_query_points
from nodtamp.ndf.model import NDFConfig, NDFModel
from nodtamp.ndf.optimize import OptimizeResult, TrajectoryResult, adapt_trajectory, ndf_optimize
from nodtamp.ndf.training import TrainConfig, load_model, train

__all__ = [
    "DescriptorField",
    "NDFConfig",
    "NDFModel",
    "OptimizeResult",
    "TrainConfig",
    "TrajectoryResult",
    "adapt_trajectory",
    "descriptor",
    "gripper_query_points",
    "load_model",
    "ndf_optimize",
    "object_query_points",
    "train",
]
