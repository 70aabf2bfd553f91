"""The M4 robot in MuJoCo / MJX: batched rollouts that label traversability per locomotion mode.

Public entry points:

* :func:`load_model` - the MJCF ``models/m4.xml`` with the height field sized for label rollouts.
* :data:`MODES` / :class:`GroundMode` - locomotion modes as data (``drive``, ``crouch``).
* :class:`LabelConfig` and :func:`label_batch` - the Chavez-Garcia style label recipe on MJX.
* :func:`reference_labels` - the identical recipe on C MuJoCo (CPU reference).
* :func:`write_dataset` - sharded, resumable dataset writer (format: :mod:`m4jax.sim.dataset`).
"""

from m4jax.sim.dataset import DatasetConfig, fill_patches, read_dataset, write_dataset
from m4jax.sim.labels import LabelConfig, LabelResult
from m4jax.sim.model import ModelConfig, load_model
from m4jax.sim.modes import MODES, GroundMode, mode_ctrl
from m4jax.sim.rollout import Labeler, label_batch, reference_labels

__all__ = [
    "ModelConfig",
    "load_model",
    "MODES",
    "GroundMode",
    "mode_ctrl",
    "LabelConfig",
    "LabelResult",
    "label_batch",
    "reference_labels",
    "write_dataset",
    "DatasetConfig",
    "fill_patches",
    "Labeler",
    "read_dataset",
]
