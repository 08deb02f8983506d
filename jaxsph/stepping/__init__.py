"""Time stepping: integrators, one step, differentiable rollouts, forward drivers, the run's
status, ensembles, and the thread-count rule.

Layer order inside: :mod:`status` and :mod:`integrators`, then :mod:`step`, :mod:`rollout`,
:mod:`driver`, :mod:`ensembles`; :mod:`threads` is a rule of thumb for the process's thread pool.
"""

from .driver import (DEFAULT_MAX_STEPS, Integration, Tracked, check_t_final, integrate, track_depth,
                     warm_up)
from .ensembles import ensemble_rollout, host_devices, stack
from .integrators import DEFAULT_INTEGRATOR, INTEGRATORS, ExplicitRK, get_integrator
from .rollout import (Rollout, check_checkpoint, check_save_steps, check_steps, compiled_rollout,
                      initial_status, is_concrete, nested_scan, rollout)
from .status import Status
from .step import (as_model_arrays, cfl_attempt, cfl_step, check_cfl, check_dt, check_max_dt, keep_if,
                   residual, step)

__all__ = ["DEFAULT_INTEGRATOR", "DEFAULT_MAX_STEPS", "INTEGRATORS", "ExplicitRK", "Integration", "Rollout",
           "Status", "Tracked", "as_model_arrays", "cfl_attempt", "cfl_step", "check_cfl", "check_checkpoint",
           "check_dt", "check_max_dt", "check_save_steps", "check_steps", "check_t_final", "compiled_rollout",
           "ensemble_rollout", "get_integrator", "host_devices", "initial_status", "integrate", "is_concrete",
           "keep_if", "nested_scan", "residual", "rollout", "stack", "step", "track_depth", "warm_up"]
