"""DisCoRL distillation: robotics-rl-srl datasets -> one student CNN, no task label.

`dataset.load` reads the robotics-rl-srl layout, `train.train` distils the teacher
probabilities with robotics-rl-srl's loss (`loss.kd_loss`), `plots` draws the loss curve
and the per-task reward bars; the CLI (`python -m omnidrive.distill`) also exports the
student to ONNX with `omnidrive.export`, ready for `omnidrive compile`.
"""

from .dataset import DatasetError, DistillData, area_resize, load, load_one, resolve_image
from .loss import MODES, TEMPERATURE, kd_loss
from .student import DEFAULT_SIZE, PUBLISHED_SIZE, flatten_width, make_student
from .train import EpochStats, TrainConfig, TrainError, TrainResult, model_input, train

__all__ = ["DEFAULT_SIZE", "DatasetError", "DistillData", "EpochStats", "MODES", "PUBLISHED_SIZE",
           "TEMPERATURE", "TrainConfig", "TrainError", "TrainResult", "area_resize",
           "flatten_width", "kd_loss", "load", "load_one", "make_student", "model_input",
           "resolve_image", "train"]
