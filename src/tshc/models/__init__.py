"""Plant models. Each module holds a frozen parameter record, a plain-Python reference step and the numba
functions the rollout kernels inline (DESIGN: the model <-> engine seam)."""

from tshc.models.bicycle import BicycleParams

__all__ = ["BicycleParams"]
