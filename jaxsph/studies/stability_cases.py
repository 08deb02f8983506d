"""The stability study's cases: adversarial scenes, how long each runs and what is checked.

Each :class:`Case` names a scene (the adversarial scenes of :mod:`jaxsph.scenes.adversarial` or a
built-in one), its discretisation, its length and the checks that apply (see
:mod:`jaxsph.studies.stability` for the criteria); :data:`CASES` is the study's list.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .._errors import JaxsphError
from ..api import DEFAULT_CFL, DEFAULT_RATIO
from ..scenes import get_scene
from ..scenes.adversarial import BEACH, CLIFF, DOUBLE_RAREFACTION, DRY_DAM, STEP_FLOW
from ..schemes import SCHEMES, get_scheme
from ..space.kernels import DEFAULT_KERNEL, get_kernel
from ..stepping.integrators import INTEGRATORS

CHECKS = ("mass", "energy", "rest")
#: kernel support over the widest particle gap for "the narrowest kernel"
NARROW_MARGIN = 1.1
ALL_SCHEMES = tuple(SCHEMES)
ALL_INTEGRATORS = tuple(INTEGRATORS)
#: the claim (``Scheme.claims``) that makes a check apply to a scheme's run: a scheme is judged
#: against what it claims (``naive`` and ``poster`` do not claim to keep a wet/dry lake at rest);
#: the other checks apply to every scheme
CLAIMED_BY = {"rest": "wet-dry-lake", "mass": "mass"}
#: schemes whose pair weights come from the kernel (``fv`` is nearest-neighbour: no kernel width)
KERNEL_SCHEMES = tuple(s for s in ALL_SCHEMES if s != "fv")


@dataclass(frozen=True)
class Case:
    """One adversarial case: a scene, its discretisation, how long it runs and what is checked.

    ``t_final`` (seconds) or ``steps`` (a fixed count) sets the length; ``quick_*`` the small
    version. ``ratio = "narrowest"`` takes :func:`narrowest_ratio`. ``checks`` is a subset of
    ``("mass", "energy", "rest")`` (see the module docstring); ``quick_pairs`` are the
    ``(scheme, integrator)`` pairs the quick sweep runs. ``dt`` fixes the step (no CFL).
    A check in :data:`CLAIMED_BY` applies to the schemes that make its claim. ``known_failures`` maps ``(scheme, integrator)`` to
    the reason a baseline is not run on this case (it fails there; :func:`known_failures`
    lists them in the study's output, so they are not hidden).
    """

    name: str
    scene: object  # a Scene or a registered name
    particles: int
    quick_particles: int
    t_final: float | None = None
    steps: int | None = None
    quick_t_final: float | None = None
    quick_steps: int | None = None
    jitter: float = 0.0
    ratio: object = DEFAULT_RATIO  # a float or "narrowest"
    cfl: float = DEFAULT_CFL
    dtype: str = "float64"
    dt: float | None = None
    schemes: tuple = ALL_SCHEMES
    integrators: tuple = ALL_INTEGRATORS
    checks: tuple = ()
    quick_pairs: tuple = ()
    seed: int = 0
    known_failures: tuple = ()  # ((scheme, integrator, reason), ...)

    def __post_init__(self):
        if (self.t_final is None) == (self.steps is None):
            raise JaxsphError(f"case {self.name!r}: give exactly one of t_final and steps")
        unknown = set(self.checks) - set(CHECKS)
        if unknown:
            raise JaxsphError(f"case {self.name!r}: unknown checks {sorted(unknown)}; choose from {CHECKS}")

    def checks_for(self, scheme) -> tuple:
        """The checks that apply to a run of this case with ``scheme`` (a name or a
        :class:`~jaxsph.schemes.Scheme`): those it claims (:data:`CLAIMED_BY`) and the others."""
        claims = get_scheme(scheme).claims
        return tuple(c for c in self.checks if c not in CLAIMED_BY or CLAIMED_BY[c] in claims)

    def sized(self, quick: bool) -> "Case":
        """The quick version (small N, short run) or the case itself."""
        if not quick:
            return self
        length = ({"t_final": self.quick_t_final or self.t_final} if self.t_final is not None
                  else {"steps": self.quick_steps or self.steps})
        return replace(self, particles=self.quick_particles, **length)


CASES = (
    Case("dry-dam", DRY_DAM, 200, 50, t_final=20.0, quick_t_final=3.0,
         checks=("mass", "energy"), quick_pairs=(("wb", "ssprk2"), ("poster", "euler"))),
    Case("lake-emerged-100k", "lake-emerged", 100, 50, steps=100_000, quick_steps=2000,
         checks=("mass", "rest"),
         quick_pairs=(("hydrostatic", "ssprk3"),)),
    Case("double-rarefaction", DOUBLE_RAREFACTION, 200, 50, t_final=10.0, quick_t_final=2.0,
         checks=("mass",), quick_pairs=(("naive", "euler"),)),
    Case("dam-beach", BEACH, 200, 50, t_final=20.0, quick_t_final=4.0,
         checks=("mass", "energy"), quick_pairs=(("wb", "euler"),)),
    Case("dam-cliff", CLIFF, 200, 50, t_final=20.0, quick_t_final=4.0,
         checks=("mass", "energy"), quick_pairs=(("hydrostatic", "euler"),),
         known_failures=(("poster", "ssprk3",
                          "the poster's own source term at the cliff's shoreline is unstable with "
                          "SSP-RK3: energy +4.2e2 relative by t = 1.1 s, the stage-CFL retries "
                          "shrink the step until 114 147 steps have not reached t = 20 (h stays "
                          ">= 0); Euler and SSP-RK2 pass"),)),
    Case("step-flow", STEP_FLOW, 200, 50, t_final=50.0, quick_t_final=5.0,
         checks=("mass",), quick_pairs=(("fv", "ssprk2"),)),
    Case("bump-shock-long", "bump-shock", 100, 50, t_final=1000.0, quick_t_final=40.0,
         quick_pairs=(("hydrodynamic", "euler"),)),
    Case("thacker-10-periods", "thacker", 100, 50,
         t_final=10 * get_scene("thacker").notes["period"],
         quick_t_final=get_scene("thacker").notes["period"],
         checks=("mass",), quick_pairs=(("poster", "ssprk3"),)),
    Case("jitter-45", DRY_DAM, 200, 50, t_final=20.0, quick_t_final=3.0, jitter=0.45,
         checks=("mass", "energy"), quick_pairs=(("wb", "euler"),)),
    Case("narrowest-kernel", DRY_DAM, 200, 50, t_final=20.0, quick_t_final=3.0,
         ratio="narrowest", schemes=KERNEL_SCHEMES, checks=("mass", "energy"),
         quick_pairs=(("hydrostatic", "ssprk2"),)),
    Case("cfl-1", DRY_DAM, 200, 50, t_final=20.0, quick_t_final=3.0, cfl=1.0,
         checks=("mass", "energy"), quick_pairs=(("fv", "euler"),)),
    Case("dry-dam-float32", DRY_DAM, 200, 50, t_final=20.0, quick_t_final=3.0,
         dtype="float32", checks=("mass", "energy"), quick_pairs=(("naive", "ssprk3"),)),
    Case("lake-emerged-float32", "lake-emerged", 100, 50, steps=100_000, quick_steps=2000,
         dtype="float32", checks=("mass", "rest"),
         quick_pairs=(("wb", "euler"),)),
)


def narrowest_ratio(particles, kernel=DEFAULT_KERNEL, margin: float = NARROW_MARGIN) -> float:
    """Smallest ``ratio = l / dx`` whose support ``kappa l`` reaches the neighbour across the
    widest gap between consecutive particles, the mirror images at the two ends included
    (``2 (x_1 - a)`` and ``2 (b - x_N)``), times ``margin``: ``ratio = margin g_max / (kappa dx)``.
    On a lattice ``g_max = dx``: ``0.55`` for the Wendland and spline kernels (``kappa = 2``)."""
    x = np.asarray(particles.x, dtype=np.float64)
    a, b = particles.domain
    gaps = np.diff(np.concatenate([[2 * a - x[0]], x, [2 * b - x[-1]]]))
    return float(margin * gaps.max() / (get_kernel(kernel).kappa * particles.mean_spacing))
