"""The distillation loss of robotics-rl-srl, and a cleaner alternative.

robotics-rl-srl (``rl_baselines/supervised_rl/policy_distillation.py``, ``loss_fn_kd``)
trains ``CNNPolicy``, whose forward already ends in a softmax, and then applies a softmax
*again* to those probabilities inside the loss, with temperature T = 0.1 on the stored
teacher probabilities::

    KD = softmax(p_teacher / T) * log(softmax(p_teacher / T) / softmax(p_student [/ T]))
    loss = KD.mean()            # mean over batch *and* actions

It has two branches. ``train()`` calls it with ``adaptive_temperature=True`` and the
continual-learning labels, which takes the per-sample-temperature branch; every label's
temperature is 0.1, and that branch divides the student's probabilities by T as well. The
other branch (``adaptive_temperature=False``) uses ``softmax(p_student)`` without T.
`Mode` names them:

* ``rlsrl``: the branch training actually ran (student term ``softmax(p_student / T)``);
  the default, so our students are trained as DisCoRL's were;
* ``rlsrl-plain``: the non-adaptive branch (``softmax(p_student)``), which caps how
  confident the student can look to the loss (its "logits" are probabilities in [0, 1]);
* ``kl``: the textbook form, KL(softmax(p_teacher / T) || softmax(student logits)), summed
  over actions and averaged over the batch; no double softmax.

Each is a KL divergence between the same sharpened teacher distribution and some monotone
function of the student's scores, so all three train the same argmax; they differ in scale
and in how hard they push towards one-hot outputs.
"""

from __future__ import annotations

import torch
from torch.nn import functional as F

#: robotics-rl-srl's TEMPERATURES["default"] (and every per-task entry).
TEMPERATURE = 0.1
MODES = ("rlsrl", "rlsrl-plain", "kl")


def kd_loss(student_logits: torch.Tensor, teacher_proba: torch.Tensor, mode: str = "rlsrl",
            temperature: float = TEMPERATURE) -> torch.Tensor:
    """Distillation loss of a batch: student logits (N, A) vs teacher probabilities (N, A)."""
    t = F.softmax(teacher_proba / temperature, dim=1)
    if mode == "kl":
        return (t * (torch.log(t.clamp_min(1e-30)) - F.log_softmax(student_logits, dim=1))).sum(1).mean()
    student_proba = F.softmax(student_logits, dim=1)  # CNNPolicy.forward's softmax
    if mode == "rlsrl":
        s = F.softmax(student_proba / temperature, dim=1)
    elif mode == "rlsrl-plain":
        s = F.softmax(student_proba, dim=1)
    else:
        raise ValueError(f"unknown loss mode {mode!r}; use one of {MODES}")
    return (t * torch.log(t / s)).mean()
