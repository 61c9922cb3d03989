"""What a student expects as input, and how to produce it from an RGB8 frame.

The firmware turns camera frames into the model's input tensor itself, so the ONNX file
has to say exactly what that tensor is. One `InputSpec` describes it and is written
into the ONNX `metadata_props` (keys below), read back by `omnidrive compile`, and used
here to build the reference inputs for parity checks. Normalisation is stored in one
form for every mode, in uint8 units: ``x = (u8 - mean) / std`` per channel.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Dict, List, Sequence

import numpy as np

#: Metadata schema version; bump when a key changes meaning.
METADATA_VERSION = "1"

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

#: Action names of the OmniRobot discrete action space (real_robots/constants.py):
#: each a 0.1 m ground-frame step, robot always facing north.
OMNIROBOT_ACTIONS = ("+x", "-x", "+y", "-y")

#: Input layouts the exporter knows. The value is the permutation applied by the
#: exported graph's first node (None: the ONNX input already is the model's layout).
LAYOUTS = {
    # Plain PyTorch convention: the ONNX input is (N, C, H, W).
    "nchw": None,
    # robotics-rl-srl: frames are (N, H, W, C) and the student sees them transposed to
    # (N, C, W, H) -- height and width swapped (np.transpose(x, (0, 3, 2, 1))).
    "rlsrl": (0, 3, 2, 1),
}

NORMALISATIONS = ("raw255", "imagenet", "unit", "perframe")

#: ``perframe``: each channel standardised over the frame, ``(u8 - mean) / (std + eps)``
#: with ``eps`` in grey levels -- the runtime's ``Normalisation::PER_FRAME``. It removes a
#: camera's exposure, gain and white balance, which the other modes leave to the model.
PERFRAME_EPS_U8 = 1.0


class SpecError(ValueError):
    """An input description that cannot be right (unknown mode, wrong lengths)."""


@dataclass(frozen=True)
class InputSpec:
    """The model input: frame size, channel order, layout and normalisation."""

    height: int
    width: int
    channels: int = 3
    channel_order: str = "RGB"
    layout: str = "nchw"
    normalisation: str = "raw255"
    mean_u8: Sequence[float] = (0.0, 0.0, 0.0)
    std_u8: Sequence[float] = (1.0, 1.0, 1.0)
    action_names: Sequence[str] = OMNIROBOT_ACTIONS
    extra: Dict[str, str] = field(default_factory=dict)

    @staticmethod
    def make(height: int, width: int, layout: str, normalisation: str,
             action_names: Sequence[str] = OMNIROBOT_ACTIONS,
             channel_order: str = "RGB") -> "InputSpec":
        """Builds a spec from a normalisation *name* (raw255, imagenet, unit or perframe).

        ``perframe`` has no fixed mean/std: they are the frame's own (see `prepare`)."""
        if layout not in LAYOUTS:
            raise SpecError(f"unknown layout {layout!r}; use one of {sorted(LAYOUTS)}")
        if normalisation in ("raw255", "perframe"):
            mean, std = (0.0,) * 3, (1.0,) * 3
        elif normalisation == "unit":
            mean, std = (0.0,) * 3, (255.0,) * 3
        elif normalisation == "imagenet":
            mean = tuple(255.0 * m for m in IMAGENET_MEAN)
            std = tuple(255.0 * s for s in IMAGENET_STD)
        else:
            raise SpecError(f"unknown normalisation {normalisation!r}; use one of {NORMALISATIONS}")
        if channel_order not in ("RGB", "BGR"):
            raise SpecError(f"channel order must be RGB or BGR, not {channel_order!r}")
        if height <= 0 or width <= 0:
            raise SpecError(f"input size must be positive, got {height}x{width}")
        return InputSpec(height=height, width=width, layout=layout, normalisation=normalisation,
                         mean_u8=mean, std_u8=std, action_names=tuple(action_names),
                         channel_order=channel_order)

    @property
    def onnx_input_shape(self) -> List[int]:
        """Shape of the exported graph's input (batch fixed to 1)."""
        if self.layout == "rlsrl":
            return [1, self.height, self.width, self.channels]
        return [1, self.channels, self.height, self.width]

    @property
    def module_input_shape(self) -> List[int]:
        """Shape of the tensor the PyTorch module itself is called with."""
        if self.layout == "rlsrl":
            return [1, self.channels, self.width, self.height]
        return [1, self.channels, self.height, self.width]

    def to_metadata(self) -> Dict[str, str]:
        """The ONNX metadata_props this spec is stored as (all values are strings)."""
        md = {
            "omnidrive.metadata_version": METADATA_VERSION,
            "omnidrive.input_height": str(self.height),
            "omnidrive.input_width": str(self.width),
            "omnidrive.input_channels": str(self.channels),
            "omnidrive.channel_order": self.channel_order,
            "omnidrive.layout": self.layout,
            "omnidrive.onnx_input_layout": "NHWC" if self.layout == "rlsrl" else "NCHW",
            "omnidrive.model_layout": "NCWH" if self.layout == "rlsrl" else "NCHW",
            "omnidrive.normalisation": self.normalisation,
            "omnidrive.input_mean_u8": json.dumps([float(m) for m in self.mean_u8]),
            "omnidrive.input_std_u8": json.dumps([float(s) for s in self.std_u8]),
            "omnidrive.action_names": json.dumps(list(self.action_names)),
            **({"omnidrive.perframe_eps_u8": json.dumps(PERFRAME_EPS_U8)}
               if self.normalisation == "perframe" else {}),
            "omnidrive.output": "logits",
            "omnidrive.postprocess": "softmax",
        }
        md.update(self.extra)
        return md

    @staticmethod
    def from_metadata(md: Dict[str, str]) -> "InputSpec":
        """Reads a spec back from ONNX metadata_props (inverse of `to_metadata`)."""
        try:
            return InputSpec(
                height=int(md["omnidrive.input_height"]),
                width=int(md["omnidrive.input_width"]),
                channels=int(md["omnidrive.input_channels"]),
                channel_order=md["omnidrive.channel_order"],
                layout=md["omnidrive.layout"],
                normalisation=md["omnidrive.normalisation"],
                mean_u8=tuple(json.loads(md["omnidrive.input_mean_u8"])),
                std_u8=tuple(json.loads(md["omnidrive.input_std_u8"])),
                action_names=tuple(json.loads(md["omnidrive.action_names"])),
            )
        except KeyError as e:
            raise SpecError(f"ONNX metadata lacks {e.args[0]}; export with omnidrive.export") from None

    def prepare(self, frames_hwc_u8: np.ndarray) -> np.ndarray:
        """RGB8 frames (N, H, W, 3) of exactly the input size -> the ONNX input tensor.

        Resizing/cropping is the firmware's job; parity checks use frames of the right size.
        """
        f = np.asarray(frames_hwc_u8)
        if f.ndim == 3:
            f = f[None]
        if f.shape[1:] != (self.height, self.width, self.channels):
            raise SpecError(f"frames are {f.shape[1:]}, model wants "
                            f"{(self.height, self.width, self.channels)}")
        if self.channel_order == "BGR":
            f = f[..., ::-1]
        if self.normalisation == "perframe":
            x = standardise_per_frame(f)
        else:
            x = (f.astype(np.float32) - np.asarray(self.mean_u8, np.float32)) / np.asarray(
                self.std_u8, np.float32)
        if self.layout == "rlsrl":
            return np.ascontiguousarray(x, dtype=np.float32)
        return np.ascontiguousarray(x.transpose(0, 3, 1, 2), dtype=np.float32)


def standardise_per_frame(frames_nhwc: np.ndarray, eps: float = PERFRAME_EPS_U8) -> np.ndarray:
    """(N, H, W, C) grey levels -> float32 ``(x - mean) / (std + eps)`` per frame and channel.

    The runtime's arithmetic: mean and population variance in float64, rounded to float32,
    then the subtraction and division in float32.
    """
    x64 = np.asarray(frames_nhwc, dtype=np.float64)
    mean = x64.mean(axis=(1, 2), keepdims=True)
    std = np.sqrt(((x64 - mean) ** 2).mean(axis=(1, 2), keepdims=True))
    denom = std.astype(np.float32) + np.float32(eps)
    return (x64.astype(np.float32) - mean.astype(np.float32)) / denom
