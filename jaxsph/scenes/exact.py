"""Exact solutions used as references (NumPy, float64).

* Lake at rest: ``h = max(H0 - Z, 0)``, ``q = 0``.
* Steady flow over a bump (Goutal & Maurel 1997; Delestre et al. 2013, SWASHES section 3.1):
  constant discharge ``q`` and Bernoulli's relation ``q^2 / (2 g h^2) + h + Z = E``, i.e. the
  cubic ``h^3 + (Z - E) h^2 + q^2/(2g) = 0`` solved branch by branch around the critical depth
  ``h_c = (q^2/g)^(1/3)``:

  - subcritical: ``E`` from the outflow depth, subcritical root everywhere;
  - supercritical: ``E`` from the inflow depth, supercritical root everywhere;
  - transcritical without shock: critical at the crest, ``E = 3/2 h_c + Z_max``, subcritical
    upstream and supercritical downstream of the crest;
  - transcritical with shock: as above up to the hydraulic jump at ``x_s``, subcritical with
    ``E`` from the outflow depth beyond; ``x_s`` where the supercritical depth ``h_1`` and the
    subcritical depth ``h_2`` are conjugate, ``h_2 = h_1/2 (sqrt(1 + 8 q^2/(g h_1^3)) - 1)``.

* Dam breaks on a flat bottom (Stoker 1957; Ritter 1892; SWASHES section 4.1): a rarefaction
  ``h = (2 c_l - (x - x0)/t)^2 / (9 g)``, then for a wet right side a constant state ``h_m`` and
  a shock of speed ``s = h_m u_m / (h_m - h_r)``, where ``h_m`` solves
  ``2 (c_l - c_m) = (h_m - h_r) sqrt(g (h_m + h_r) / (2 h_m h_r))``.

* Thacker's planar surface in a parabolic bowl (Thacker 1981; SWASHES section 4.2.2) and
  MacDonald's steady channels with Manning friction (MacDonald et al. 1997; SWASHES section 3.2): see
  :func:`thacker` and :func:`macdonald_topography`.
"""

from __future__ import annotations

import numpy as np


def _bisect(fun, lo, hi, iterations=200):
    """Vectorised bisection for a sign change of ``fun`` on ``[lo, hi]``."""
    lo = np.array(lo, dtype=np.float64)
    hi = np.array(hi, dtype=np.float64)
    f_lo = fun(lo)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        f_mid = fun(mid)
        same = np.sign(f_mid) == np.sign(f_lo)
        lo = np.where(same, mid, lo)
        f_lo = np.where(same, f_mid, f_lo)
        hi = np.where(same, hi, mid)
    return 0.5 * (lo + hi)


def lake_at_rest(Z, level):
    """Depth of a lake with free surface ``level`` over topography ``Z`` (dry where ``Z >= level``)."""
    Z = np.asarray(Z, dtype=np.float64)
    return np.maximum(level - Z, 0.0), np.zeros_like(Z)


def critical_depth(q, g):
    return (q * q / g) ** (1.0 / 3.0)


def bernoulli_depth(Z, q, energy, g, branch):
    """Root of ``q^2/(2 g h^2) + h + Z = E`` on the ``"sub"`` or ``"super"`` critical branch."""
    Z = np.asarray(Z, dtype=np.float64)
    hc = critical_depth(q, g)

    def excess(h):
        return q * q / (2 * g * h * h) + h + Z - energy

    if branch == "sub":
        return _bisect(excess, np.full_like(Z, hc), np.full_like(Z, energy - Z.min() + hc + 1.0))
    return _bisect(excess, np.full_like(Z, 1e-12 * hc), np.full_like(Z, hc))


def conjugate_depth(h1, q, g):
    """Depth after a hydraulic jump from depth ``h1`` at discharge ``q``."""
    froude2 = q * q / (g * h1**3)
    return 0.5 * h1 * (np.sqrt(1 + 8 * froude2) - 1)


def bump_subcritical(x, Z, q, h_out, g, z_out=0.0):
    energy = q * q / (2 * g * h_out**2) + h_out + z_out
    return bernoulli_depth(Z, q, energy, g, "sub"), np.full_like(np.asarray(Z, float), q)


def bump_supercritical(x, Z, q, h_in, g, z_in=0.0):
    """Supercritical everywhere: ``E`` from the inflow depth ``h_in``, supercritical root."""
    energy = q * q / (2 * g * h_in**2) + h_in + z_in
    return bernoulli_depth(Z, q, energy, g, "super"), np.full_like(np.asarray(Z, float), q)


def bump_transcritical(x, Z, q, g, x_crest, z_crest):
    x = np.asarray(x, dtype=np.float64)
    energy = 1.5 * critical_depth(q, g) + z_crest
    # At the crest both branches meet at h_c; clip Z to the crest for round-off safety.
    Zc = np.minimum(np.asarray(Z, dtype=np.float64), z_crest)
    h = np.where(x <= x_crest, bernoulli_depth(Zc, q, energy, g, "sub"),
                 bernoulli_depth(Zc, q, energy, g, "super"))
    return h, np.full_like(x, q)


def shock_position(topography, q, h_out, g, x_crest, z_crest, x_end, z_out=0.0):
    """Jump position ``x_s`` in ``(x_crest, x_end)`` for the bump with shock."""
    e_up = 1.5 * critical_depth(q, g) + z_crest
    e_down = q * q / (2 * g * h_out**2) + h_out + z_out

    def mismatch(xs):
        zs = np.minimum(topography(xs), z_crest)
        h1 = bernoulli_depth(zs, q, e_up, g, "super")
        h2 = bernoulli_depth(zs, q, e_down, g, "sub")
        return conjugate_depth(h1, q, g) - h2

    # Downstream of the crest the subcritical branch exists only where
    # E_down - Z(x) >= 3/2 h_c; the jump lies between that point and the outflow.
    z_limit = e_down - 1.5 * critical_depth(q, g)
    x_min = float(_bisect(lambda xs: topography(xs) - z_limit, np.array([x_crest]),
                          np.array([x_end]), iterations=100)[0])
    lo = np.array([x_min])
    hi = np.array([x_end])
    return float(_bisect(mismatch, lo, hi, iterations=100)[0])


def bump_shock(x, Z, q, h_out, g, x_crest, z_crest, x_shock, z_out=0.0):
    x = np.asarray(x, dtype=np.float64)
    Zc = np.minimum(np.asarray(Z, dtype=np.float64), z_crest)
    e_up = 1.5 * critical_depth(q, g) + z_crest
    e_down = q * q / (2 * g * h_out**2) + h_out + z_out
    h = np.where(
        x <= x_crest,
        bernoulli_depth(Zc, q, e_up, g, "sub"),
        np.where(x < x_shock, bernoulli_depth(Zc, q, e_up, g, "super"),
                 bernoulli_depth(Zc, q, e_down, g, "sub")),
    )
    return h, np.full_like(x, q)


def dam_break(x, t, h_left, h_right, x_dam, g):
    """Stoker (``h_right > 0``) or Ritter (``h_right = 0``) dam break at time ``t > 0``."""
    x = np.asarray(x, dtype=np.float64)
    c_l = np.sqrt(g * h_left)
    if h_right > 0:
        def mismatch(hm):
            return 2 * (c_l - np.sqrt(g * hm)) - (hm - h_right) * np.sqrt(
                g * (hm + h_right) / (2 * hm * h_right))
        h_m = float(_bisect(mismatch, np.array([h_right]), np.array([h_left]))[0])
        c_m = np.sqrt(g * h_m)
        u_m = 2 * (c_l - c_m)
        shock = x_dam + h_m * u_m / (h_m - h_right) * t
        fan_end = x_dam + (u_m - c_m) * t
    else:
        h_m = u_m = 0.0
        fan_end = shock = x_dam + 2 * c_l * t
    xi = (x - x_dam) / t
    h_fan = (2 * c_l - xi) ** 2 / (9 * g)
    u_fan = 2.0 / 3.0 * (xi + c_l)
    fan = (x >= x_dam - c_l * t) & (x <= fan_end)
    middle = (x > fan_end) & (x <= shock)
    h = np.where(x < x_dam - c_l * t, h_left,
                 np.where(fan, h_fan, np.where(middle, h_m, h_right)))
    u = np.where(fan, u_fan, np.where(middle, u_m, 0.0))
    return h, h * u


def thacker(x, t, h0, a, x_centre, g):
    """Thacker's oscillating lake with a planar surface in the bowl ``Z = h0 (x - x_c)^2 / a^2``.

    With ``omega = sqrt(2 g h0) / a`` the water body keeps its shape and swings as a whole:
    centre ``x_c + s(t)``, ``s(t) = -(a/2) cos(omega t)``, uniform velocity ``u = s'(t)``::

        h = max(0, h0 (1 - (x - x_c - s)^2 / a^2)),   u = (a omega / 2) sin(omega t)

    (substituting into the shallow-water equations: ``u' = -g d_x(h + Z)`` and
    ``h_t + u h_x = 0`` hold exactly). For ``a = 1`` this is SWASHES 4.2.2 with
    ``B = sqrt(2 g h0) / (2 a)``, ``u = B sin(omega t)``; the datum is shifted by ``h0`` so that
    ``min Z = 0`` (``h`` and ``q`` do not depend on it).
    """
    x = np.asarray(x, dtype=np.float64)
    omega = np.sqrt(2.0 * g * h0) / a
    shift = -0.5 * a * np.cos(omega * t)
    u = 0.5 * a * omega * np.sin(omega * t)
    h = np.maximum(0.0, h0 * (1.0 - ((x - x_centre - shift) / a) ** 2))
    return h, h * u


def simple_wave(x, t, amplitude, length, h_ref, g, iterations=60):
    """Right-going simple wave on a flat, periodic channel of length ``length``, before it breaks.

    Initially ``h_0(x) = h_ref + amplitude sin(2 pi x / length)`` and ``u_0 = 2 (c_0 - c_ref)``
    (``c = sqrt(g h)``), so that the left-going Riemann invariant ``u - 2 c = -2 c_ref`` is the
    same everywhere. Then ``h`` is constant along the straight characteristics
    ``x = xi + lambda(xi) t`` with ``lambda = u + c = 3 c_0(xi) - 2 c_ref`` (e.g. LeVeque 2002,
    section 13.8), and ``h(x, t) = h_0(xi)`` with ``xi`` the root of
    ``xi + lambda(xi) t - x = 0`` (mod ``length``), found by Newton's method (monotone while
    ``1 + lambda'(xi) t > 0``, i.e. before the breaking time ``1 / max(-lambda')``)."""
    x = np.asarray(x, dtype=np.float64)
    k = 2.0 * np.pi / length
    c_ref = np.sqrt(g * h_ref)

    def depth(xi):
        return h_ref + amplitude * np.sin(k * xi)

    def speed(xi):
        return 3.0 * np.sqrt(g * depth(xi)) - 2.0 * c_ref

    def speed_slope(xi):
        return 1.5 * np.sqrt(g / depth(xi)) * amplitude * k * np.cos(k * xi)

    if t > 0 and 1.0 + t * np.min(speed_slope(np.linspace(0.0, length, 4097))) <= 0:
        raise ValueError(f"the simple wave has broken before t = {t}")
    xi = x - speed(x) * t
    for _ in range(iterations):
        xi = xi - (xi + speed(xi) * t - x) / (1.0 + speed_slope(xi) * t)
    h = depth(xi)
    return h, h * (2.0 * (np.sqrt(g * h) - c_ref))


def gauss_legendre(fun, lo, hi, panels=64, order=10):
    """``int_lo^hi fun(s) ds`` by composite Gauss-Legendre quadrature, vectorised over ``lo``.

    ``panels`` equal panels of ``order`` nodes each: exact for polynomials of degree
    ``2 order - 1`` per panel; for the smooth MacDonald integrands the error at the defaults is
    at round-off level (see :func:`macdonald_topography`).
    """
    lo = np.asarray(lo, dtype=np.float64)[..., None, None]
    hi = np.asarray(hi, dtype=np.float64)[..., None, None]
    nodes, weights = np.polynomial.legendre.leggauss(order)
    edges = np.arange(panels)[:, None]
    width = (hi - lo) / panels
    s = lo + width * (edges + 0.5 * (nodes[None, :] + 1.0))
    return np.sum(fun(s) * weights[None, :] * 0.5 * width, axis=(-2, -1))


def macdonald_slope(depth, depth_slope, q, n, g):
    """``Z'(x) = -(1 - q^2 / (g h^3)) h'(x) - n^2 q^2 / h^(10/3)`` for a prescribed steady ``h(x)``.

    This is the steady momentum balance ``(1 - Fr^2) h' = -Z' - S_f`` with Manning's
    ``S_f = n^2 q^2 / h^(10/3)`` (MacDonald et al. 1997; SWASHES section 3.2), solved for ``Z'``.
    """
    def slope(x):
        h = depth(x)
        return -(1.0 - q * q / (g * h**3)) * depth_slope(x) - n * n * q * q / h ** (10.0 / 3.0)

    return slope


def macdonald_topography(depth, depth_slope, q, n, g, x_end, breaks=(), panels=64, order=10):
    """``Z(x) = -int_x^{x_end} Z'(s) ds`` (so ``Z(x_end) = 0``), by :func:`gauss_legendre`.

    Intervals are split at ``breaks`` (where ``h`` changes formula), so every panel integrates
    a smooth function. Returns a NumPy function of ``x``.
    """
    slope = macdonald_slope(depth, depth_slope, q, n, g)
    points = sorted(float(b) for b in breaks)

    def Z(x):
        x = np.asarray(x, dtype=np.float64)
        # [x, max(x, b_1)], [max(x, b_1), max(x, b_2)], ..., [max(x, b_k), x_end]
        ends = [np.maximum(x, b) for b in points] + [np.full_like(x, float(x_end))]
        total, start = np.zeros_like(x), x
        for stop in ends:
            total = total + gauss_legendre(slope, start, stop, panels, order)
            start = stop
        return -total

    return Z
