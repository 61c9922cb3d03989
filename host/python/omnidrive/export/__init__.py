"""Student export: PyTorch module or robotics-rl-srl pickle -> ONNX with omnidrive metadata.

    python -m omnidrive.export --pickle distillation_model.pkl -o student.onnx --input-norm raw255
    python -m omnidrive.export --synth custom_cnn:64 -o student64.onnx
    python -m omnidrive.export --module mypkg.nets:make_student --state-dict w.pt \
        --input-size 64x64 --layout nchw -o student.onnx

Then `omnidrive compile student.onnx -o student.odm`.
"""

from .onnx_export import (Agreement, ExportError, check_export, compare, export, read_spec,
                          run_onnxruntime, run_torch, sample_frames)
from .preprocess import InputSpec, SpecError
from .rlsrl import StudentImportError, load_student

__all__ = ["Agreement", "ExportError", "InputSpec", "SpecError", "StudentImportError",
           "check_export", "compare", "export", "load_student", "read_spec", "run_onnxruntime",
           "run_torch", "sample_frames"]
