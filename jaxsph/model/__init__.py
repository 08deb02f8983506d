"""The semi-discrete model: state, differentiable parameters and the static configuration of a
discretisation (:class:`Model`, assembled by :func:`make_model`)."""

from .build import check_order, default_weights, make_model, resolve_weights
from .model import Model
from .state import DTYPES, Frozen, Params, State, check_x64, enable_x64, get_dtype

__all__ = ["DTYPES", "Frozen", "Model", "Params", "State", "check_order", "check_x64", "default_weights",
           "enable_x64", "get_dtype", "make_model", "resolve_weights"]
