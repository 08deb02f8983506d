"""The outcome of a forward run: :class:`Result`."""

from __future__ import annotations

import contextlib
import os
import uuid
from dataclasses import dataclass, field

import numpy as np

from ._errors import JaxsphError
from .effects import describe
from .scenes import Scene, call_user_code, get_scene
from .space import norms
from .stepping.status import Status


@dataclass
class Result:
    """Outcome of :func:`simulate`. Arrays are NumPy, over the interior particles (sorted)."""

    scene: str
    scheme: str
    integrator: str
    kernel: str
    weights: str
    ratio: float
    jitter: float
    x: np.ndarray
    w: np.ndarray
    h: np.ndarray
    q: np.ndarray
    Z: np.ndarray
    t: float
    steps: int
    residual: float
    converged: bool | None
    wall_time: float
    compile_time: float
    times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    history_h: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    history_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    scene_def: Scene | None = field(default=None, repr=False)
    share: np.ndarray | None = None  # hydrodynamic share per particle at the end (Problem.share)
    order: int = 1  # spatial order (2: limited reconstruction, see jaxsph.space.reconstruction)
    limiter: str | None = None  # the reconstruction's limiter (order 2)
    status: Status | None = None  # the run's status (only non-fatal flags: a failed run raises)
    rejected: int = 0  # CFL steps retried because a later stage broke the CFL condition
    kernel_path: str = ""  # where the scheme's forward tendency ran (Model.kernel_path.reason)
    complete: bool = True  # False: the part of a run done before Ctrl-C or an error stopped it

    @property
    def n(self) -> int:
        return int(self.x.size)

    @property
    def H(self) -> np.ndarray:
        return self.h + self.Z

    @property
    def u(self) -> np.ndarray:
        return np.where(self.h > 0, self.q / np.where(self.h > 0, self.h, 1.0), 0.0)

    @property
    def scene_spec(self) -> Scene:
        """The scene definition: the one the run used, else the registered one of that name."""
        return self.scene_def if self.scene_def is not None else get_scene(self.scene)

    def exact(self, t: float | None = None):
        """Exact ``(h, q)`` at the particles (``None`` if the scene has none). A scene's
        ``exact`` that raises, or returns anything but two finite arrays of one value per
        particle, gives one :class:`JaxsphError` naming the scene."""
        sc = self.scene_spec
        if sc.exact is None:
            return None
        where = f"scene {self.scene!r}: exact()"
        ref = call_user_code(where, sc.exact, self.x, self.Z, self.t if t is None else t)
        try:
            h, q = (np.asarray(v, dtype=np.float64) for v in ref)
        except (TypeError, ValueError):
            raise JaxsphError(f"{where} must return (h, q), two arrays of real numbers") from None
        n = self.x.shape[0]
        if h.shape != (n,) or q.shape != (n,):
            raise JaxsphError(f"{where} must return (h, q) with one value per particle ({n}), got "
                              f"shapes {h.shape} and {q.shape}")
        if not (np.all(np.isfinite(h)) and np.all(np.isfinite(q))):
            raise JaxsphError(f"{where} returned NaN or infinite values")
        return h, q

    def l1_error(self) -> float:
        """``(1/L) sum_i w_i |h_i - h_exact(x_i)|``."""
        ref = self.exact()
        if ref is None:
            raise JaxsphError(f"scene {self.scene!r} has no exact solution")
        return norms.l1(self.w, self.h - ref[0])

    def gauges(self):
        """``(positions, times, h, q)`` at the scene's gauges, from the saved frames (run with
        ``save_every``); ``h`` and ``q`` have shape ``(len(times), len(positions))`` and are
        linear interpolations between the particles."""
        positions = np.asarray(self.scene_spec.gauges, dtype=np.float64)
        if positions.size == 0:
            raise JaxsphError(f"scene {self.scene!r} declares no gauges")
        if self.times.size == 0:
            raise JaxsphError("gauge series need saved frames: run with save_every")
        h = np.stack([np.interp(positions, self.x, frame) for frame in self.history_h])
        q = np.stack([np.interp(positions, self.x, frame) for frame in self.history_q])
        return positions, self.times, h, q

    def save_npz(self, path) -> None:
        """Write the result to ``path`` (``.npz`` appended where missing, as ``np.savez`` does)
        atomically: into a temporary file in the same folder, renamed onto ``path`` once complete,
        so an interrupted write leaves either the old file or the new one, never a truncated one."""
        path = os.fspath(path)
        if not path.endswith(".npz"):
            path += ".npz"
        folder, name = os.path.split(os.path.abspath(path))
        partial = os.path.join(folder, f".{name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.partial")
        try:
            with open(partial, "xb") as file:  # the umask's permissions, as np.savez gives
                self._write_npz(file)
            os.replace(partial, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(partial)
            raise

    def _write_npz(self, file) -> None:
        np.savez(
            file, x=self.x, w=self.w, h=self.h, q=self.q, Z=self.Z, t=np.float64(self.t),
            steps=np.int64(self.steps), residual=np.float64(self.residual),
            times=self.times, history_h=self.history_h, history_q=self.history_q,
            scene=self.scene, scheme=self.scheme, integrator=self.integrator, kernel=self.kernel,
            weights=self.weights, order=np.int64(self.order), limiter=str(self.limiter),
            ratio=np.float64(self.ratio), jitter=np.float64(self.jitter),
            effects=describe(self.scene_spec.effects), kernel_path=self.kernel_path,
            complete=np.bool_(self.complete),
        )
