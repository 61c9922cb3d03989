"""Pluggable task teachers: policies on the ground-truth state, as ONNX.

``omnidrive eval|sim dataset|pipeline --teacher onnx:PATH`` runs such a policy in place of
the simulator's oracle. This package reads the state from datasets (`state`), fits a small
MLP to an oracle's probabilities as a stand-in for an RL-trained teacher and exports it
(`fit`); ``python -m omnidrive.teacher fit`` is the command line. See
``docs/pipeline/teachers.md`` for the contract and how to plug in your own RL policy.
"""

from .state import STATE_FIELDS, STATE_LAYOUT, STATE_LEN, StateData, TeacherDataError, load_states, state_vectors
from .fit import (FitConfig, FitResult, RelativeStateAdapter, TeacherExportError, TeacherMLP, check_export,
                  export_teacher, fit, teacher_metadata)

__all__ = [
    "STATE_FIELDS", "STATE_LAYOUT", "STATE_LEN", "StateData", "TeacherDataError", "load_states",
    "state_vectors", "FitConfig", "FitResult", "RelativeStateAdapter", "TeacherExportError", "TeacherMLP",
    "check_export", "export_teacher", "fit", "teacher_metadata",
]
