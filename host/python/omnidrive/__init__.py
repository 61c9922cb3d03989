"""omnidrive's host side in Python: PyTorch export, DisCoRL distillation and the
python-can bridge to the robot (real, or the simulator over vcan0)."""

__version__ = "0.1.0"
