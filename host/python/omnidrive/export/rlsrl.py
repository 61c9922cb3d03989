"""Import robotics-rl-srl / DisCoRL student pickles without robotics-rl-srl installed.

`PolicyDistillationModel.save` does ``pickle.dump(self.__dict__)`` with torch ~1.0 modules
inside, their tensors saved from CUDA. Unpickling that today needs a custom
`Unpickler.find_class`:

* the project's classes (``CNNPolicy``, ``CustomCNN``, any ``srl_zoo``/``rl_baselines``
  class) and every ``torch.nn`` module become `PickledObject` records that only keep their
  attribute dict -- we never run old module code, we rebuild the network from the
  recorded layer attributes and weights;
* ``torch.storage._load_from_bytes`` -> ``torch.load(..., map_location="cpu",
  weights_only=False)`` (the storages were CUDA);
* ``torch.nn.backends.thnn._get_thnn_function_backend`` (gone from torch) -> a no-op;
* ``torch.device`` -> the CPU device; ``torch.optim.adam.Adam`` (old state without
  ``defaults``) -> a `PickledObject`.

`load_student` returns a plain `torch.nn.Module` that computes the student's logits.
"""

from __future__ import annotations

import hashlib
import io
import pickle
from pathlib import Path
from typing import Any, Dict, List, Optional

import torch
from torch import nn


class StudentImportError(Exception):
    """A pickle that is not a robotics-rl-srl student this importer understands."""


class PickledObject:
    """Stand-in for a class we must not (or cannot) import: keeps only its state."""

    qualname: str = "?"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args = args

    def __setstate__(self, state: Any) -> None:
        if isinstance(state, dict):
            self.__dict__.update(state)
        else:
            self.__dict__["_state"] = state

    def __repr__(self) -> str:
        return f"<pickled {self.qualname}>"


_STAND_INS: Dict[str, type] = {}


def _stand_in(module: str, name: str) -> type:
    key = f"{module}.{name}"
    if key not in _STAND_INS:
        _STAND_INS[key] = type(name, (PickledObject,), {"qualname": key})
    return _STAND_INS[key]


def _load_storage(b: bytes) -> Any:
    return torch.load(io.BytesIO(b), map_location="cpu", weights_only=False)


def _cpu_device(*_args: Any, **_kwargs: Any) -> torch.device:
    return torch.device("cpu")


def _no_backend(*_args: Any, **_kwargs: Any) -> None:
    return None


class StudentUnpickler(pickle.Unpickler):
    """Maps the classes of an old robotics-rl-srl pickle onto things that exist today."""

    _PROJECT_PREFIXES = ("rl_baselines", "srl_zoo", "environments", "state_representation",
                         "real_robots", "replay")

    def find_class(self, module: str, name: str) -> Any:  # noqa: D401 (pickle API)
        if module == "torch.storage" and name == "_load_from_bytes":
            return _load_storage
        if module == "torch.nn.backends.thnn" and name == "_get_thnn_function_backend":
            return _no_backend
        if module == "torch" and name == "device":
            return _cpu_device
        if module.startswith("torch.optim"):
            return _stand_in(module, name)
        if module.startswith("torch.nn.modules") or module.startswith(self._PROJECT_PREFIXES):
            return _stand_in(module, name)
        if module.startswith("torch") or module in ("collections", "numpy", "numpy.core.multiarray",
                                                    "numpy._core.multiarray", "builtins", "_codecs"):
            return super().find_class(module, name)
        raise StudentImportError(f"pickle references {module}.{name}, which a student pickle "
                           f"should not contain; refusing to import it")


def read_pickle(path: Path) -> Dict[str, Any]:
    """Unpickles a student file into a dict (the saved ``PolicyDistillationModel.__dict__``)."""
    with open(path, "rb") as f:
        obj = StudentUnpickler(f).load()
    if not isinstance(obj, dict) or "model" not in obj:
        raise StudentImportError(f"{path}: expected the dict of a PolicyDistillationModel with a "
                           f"'model' key, got {type(obj).__name__}")
    return obj


def _kind(obj: Any) -> str:
    return getattr(obj, "qualname", type(obj).__name__).rsplit(".", 1)[-1]


def _children(obj: Any) -> Dict[str, Any]:
    mods = getattr(obj, "_modules", None)
    if mods is None:
        raise StudentImportError(f"{obj!r} has no sub-modules")
    return dict(mods)


def _param(obj: Any, name: str) -> Optional[torch.Tensor]:
    for store in ("_parameters", "_buffers"):
        d = getattr(obj, store, None) or {}
        if name in d and d[name] is not None:
            return d[name].detach().to(torch.float32).clone()
    return None


def _pair(v: Any) -> tuple:
    return tuple(v) if isinstance(v, (tuple, list)) else (v, v)


def rebuild_layer(obj: Any) -> nn.Module:
    """One pickled torch.nn layer -> the same layer, freshly built, weights loaded."""
    kind = _kind(obj)
    if kind == "Conv2d":
        w = _param(obj, "weight")
        b = _param(obj, "bias")
        if w is None:
            raise StudentImportError("Conv2d without weight")
        groups = getattr(obj, "groups", 1)
        layer = nn.Conv2d(w.shape[1] * groups, w.shape[0], kernel_size=_pair(obj.kernel_size),
                          stride=_pair(obj.stride), padding=_pair(obj.padding),
                          dilation=_pair(getattr(obj, "dilation", 1)), groups=groups,
                          bias=b is not None)
        with torch.no_grad():
            layer.weight.copy_(w)
            if b is not None:
                layer.bias.copy_(b)
        return layer
    if kind in ("BatchNorm2d", "BatchNorm1d"):
        rm = _param(obj, "running_mean")
        rv = _param(obj, "running_var")
        if rm is None or rv is None:
            raise StudentImportError(f"{kind} without running statistics")
        cls = nn.BatchNorm2d if kind == "BatchNorm2d" else nn.BatchNorm1d
        layer = cls(rm.shape[0], eps=float(obj.eps), affine=getattr(obj, "affine", True))
        with torch.no_grad():
            layer.running_mean.copy_(rm)
            layer.running_var.copy_(rv)
            if layer.affine:
                layer.weight.copy_(_param(obj, "weight"))
                layer.bias.copy_(_param(obj, "bias"))
        return layer
    if kind == "ReLU":
        return nn.ReLU()
    if kind == "Tanh":
        return nn.Tanh()
    if kind == "MaxPool2d":
        if getattr(obj, "ceil_mode", False) or _pair(getattr(obj, "dilation", 1)) != (1, 1):
            raise StudentImportError("MaxPool2d with ceil_mode or dilation is not supported")
        return nn.MaxPool2d(kernel_size=_pair(obj.kernel_size),
                            stride=_pair(obj.stride if obj.stride is not None else obj.kernel_size),
                            padding=_pair(obj.padding))
    if kind == "AvgPool2d":
        return nn.AvgPool2d(kernel_size=_pair(obj.kernel_size), stride=_pair(obj.stride),
                            padding=_pair(obj.padding),
                            count_include_pad=getattr(obj, "count_include_pad", True))
    if kind == "Linear":
        w = _param(obj, "weight")
        b = _param(obj, "bias")
        layer = nn.Linear(w.shape[1], w.shape[0], bias=b is not None)
        with torch.no_grad():
            layer.weight.copy_(w)
            if b is not None:
                layer.bias.copy_(b)
        return layer
    if kind == "Sequential":
        return nn.Sequential(*[rebuild_layer(c) for c in _children(obj).values()])
    raise StudentImportError(f"layer type {kind} is not supported by the student importer")


class CustomCNN(nn.Module):
    """srl_zoo's CustomCNN, rebuilt: ``conv_layers`` -> flatten -> ``fc`` (logits)."""

    def __init__(self, conv_layers: nn.Sequential, fc: nn.Linear) -> None:
        super().__init__()
        self.conv_layers = conv_layers
        self.fc = fc

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv_layers(x)
        return self.fc(torch.flatten(x, 1))


class StudentInfo:
    """What the pickle says about the student besides its weights."""

    def __init__(self, state: Dict[str, Any], path: Path, sha256: str) -> None:
        self.path = path
        self.sha256 = sha256
        self.seed = state.get("seed")
        self.state_dim = state.get("state_dim")
        self.batch_size = state.get("batch_size")
        self.srl_model = state.get("srl_model")


def _find_custom_cnn(policy: Any) -> Any:
    """CNNPolicy.model is the CustomCNN; accept a bare CustomCNN too."""
    if _kind(policy) == "CustomCNN":
        return policy
    for child in _children(policy).values():
        if _kind(child) == "CustomCNN":
            return child
    raise StudentImportError(f"no CustomCNN inside {policy!r}; found "
                       f"{[_kind(c) for c in _children(policy).values()]}")


def load_student(path: Path) -> tuple:
    """Pickle -> (plain torch module computing logits, in eval mode; `StudentInfo`)."""
    path = Path(path)
    data = path.read_bytes()
    sha = hashlib.sha256(data).hexdigest()
    state = read_pickle(path)
    cnn = _find_custom_cnn(state["model"])
    kids = _children(cnn)
    if "conv_layers" not in kids or "fc" not in kids:
        raise StudentImportError(f"CustomCNN without conv_layers/fc: has {list(kids)}")
    model = CustomCNN(rebuild_layer(kids["conv_layers"]), rebuild_layer(kids["fc"]))
    model.eval()
    return model, StudentInfo(state, path, sha)


def layer_summary(model: nn.Module) -> List[str]:
    """One line per leaf layer, for logs and docs."""
    return [f"{name}: {m}" for name, m in model.named_modules() if not list(m.children())]
