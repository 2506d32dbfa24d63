"""The numpy peer of the bake stage: docs/MODEL.md sections 2 to 7 transcribed straight into numpy,
one array operation over all cells at a time, on one thread, for a distant light and a distant
viewer. It takes the cells that sparklebake's rasteriser made (normals and areas), bakes the same
channels (R, G, B, N and mean.R, mean.G, mean.B) with the masking model, and times that, as
`cargo bench --bench bake -- peer` compares it with the bake stage.

What it leaves out, so that it is the straight transcription and not a second sparklebake:
eq. (4) holds everywhere (no integral over the light's disc, section 10), P is evaluated by its
formula, and every cell is evaluated (no normal table). Its <sigma> is tabulated once over
cos theta_p, as the model defines it, before the clock starts.

Usage: python3 numpy_peer.py CELLS.f64 PARAMS_JSON
CELLS.f64: n x 4 float64 (normal x, y, z, area in m^2). PARAMS_JSON: light and view (unit),
light_radius_rad, seed and the paint in SI units (the bench writes it from the paint it bakes).
Prints one line: best-of-three seconds, cells, sparkles, and over all cells the average of R and
of mean.R with the standard error of the first.
"""

import json
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def simpson(f, a, b, n=2048):
    x = np.linspace(a, b, n + 1)
    w = np.ones(n + 1)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    return (f(x) * w).sum(axis=-1) * (b - a) / n / 3.0


def flake_tables(sigma):
    """P's normalisation over cos beta and <sigma>(cos theta_p) on 257 nodes."""
    beta_max = min(9.0 * sigma, np.pi / 2)
    raw = lambda b: np.exp(-0.5 * (b / sigma) ** 2)  # noqa: E731
    norm = simpson(lambda b: raw(b) * np.sin(b), 0.0, beta_max)
    cos_t = np.linspace(0.0, 1.0, 257)[:, None]
    sin_t = np.sqrt(1.0 - cos_t**2)

    def integrand(b):
        # The mean of |cos| between a ray at theta and a flake normal at beta, over the azimuth.
        a, c = np.cos(b) * cos_t, np.sin(b) * sin_t
        phi0 = np.arccos(np.clip(-a / np.maximum(c, 1e-300), -1.0, 1.0))
        mean_abs = np.where(a >= c, a, a * (2.0 * phi0 / np.pi - 1.0) + 2.0 / np.pi * c * np.sin(phi0))
        return raw(b) * np.sin(b) * mean_abs

    return beta_max, norm, simpson(integrand, 0.0, beta_max) / norm


def fresnel(cos_i, cos_t, eta):
    rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t)
    rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t)
    return 0.5 * (rs * rs + rp * rp)


def bake(n, area, q, tables, rng):
    beta_max, norm, sigma_tab = tables
    eta, h = q["ior"], q["thickness_m"]
    out = {}
    # Section 2: the cell's geometry, refracted (eq. 8).
    dirs = {}
    for name in ("light", "view"):
        d = np.asarray(q[name])
        cos = n @ d
        tangential = d[None, :] - cos[:, None] * n
        s2 = (tangential * tangential).sum(axis=1) / eta**2
        cos_p = np.sqrt(np.clip(1.0 - s2, 0.0, None))
        dirs[name] = (cos, tangential / eta + cos_p[:, None] * n, cos_p, s2)
    (cl, vl, clp, s2l), (cv, vv, cvp, s2v) = dirs["light"], dirs["view"]
    lit = (cl > 0) & (cv > 0) & (s2l < 1) & (s2v < 1) & (area > 0)
    hv = vl + vv
    hv /= np.linalg.norm(hv, axis=1)[:, None]
    cos_beta = np.clip((hv * n).sum(axis=1), -1.0, 1.0)
    cos_alpha = np.clip((vv * hv).sum(axis=1), 0.0, 1.0)
    beta = np.arccos(cos_beta)
    p = np.where(beta <= beta_max, np.exp(-0.5 * (beta / q["sigma_rad"]) ** 2) / norm, 0.0)
    transmission = (1.0 - fresnel(cl, clp, eta)) * (1.0 - fresnel(cv, cvp, eta))
    lit &= (p > 0) & (cos_alpha > 0) & (transmission > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        # Eq. (4) and (5): the expected count with masking, down to the depth cut-off.
        delta2 = q["light_radius_rad"] ** 2
        pr = p * delta2 * cl / (8.0 * eta**2 * clp * cos_alpha)
        rp = q["f0"][None, :] + (1.0 - q["f0"][None, :]) * ((1.0 - cos_alpha) ** 5)[:, None]
        nodes = np.linspace(0.0, 1.0, 257)
        sigma_l, sigma_v = np.interp(clp, nodes, sigma_tab), np.interp(cvp, nodes, sigma_tab)
        t = np.empty((n.shape[0], 3))
        for c in range(3):
            fixed, flakes = q["k"][c] + q["c1"][c], q["ds_per_m"] * (1.0 - q["tp"][c])
            t[:, c] = (fixed + flakes * sigma_l) / clp + (fixed + flakes * sigma_v) / cvp
        t_min = t.min(axis=1)
        depth = np.minimum(h, q["cutoff_t"] / t_min)
        expected = np.where(lit, area * q["nu_per_m3"] * depth * pr, 0.0)
        # Section 7: the analytic mean, f_flake cos theta'.
        depth_factor = -np.expm1(-t * h) / t
        mean = (q["ds_per_m"] * p * transmission * cl / (8.0 * np.pi * eta**2 * clp * cvp))[:, None] * rp * depth_factor
        out["mean"] = np.where(lit[:, None], mean, 0.0)
        # Section 5: Bernoulli below the threshold, Poisson above.
        u = rng.random(expected.shape[0])
        count = np.where(expected < q["bernoulli_below"], u < expected, rng.poisson(expected)).astype(np.int64)
        cell = np.repeat(np.arange(expected.shape[0]), count)
        s = rng.normal(q["area_mean_m2"], q["area_sd_m2"], cell.shape[0])
        while (bad := s <= 0).any():
            s[bad] = rng.normal(q["area_mean_m2"], q["area_sd_m2"], bad.sum())
        z = rng.random(cell.shape[0]) * depth[cell]
        # Section 6: each sparkle's luminance per unit E_perp.
        scale = transmission * cos_alpha / (np.pi * delta2 * area * cvp)
        energy = (rp[cell] * (scale[cell] * s)[:, None]) * np.exp(-t[cell] * z[:, None])
    out["rgb"] = np.stack([np.bincount(cell, energy[:, c], expected.shape[0]) for c in range(3)], axis=1)
    out["count"] = count
    return out


def main():
    cells = np.fromfile(sys.argv[1], dtype=np.float64).reshape(-1, 4)
    q = json.loads(sys.argv[2])
    for key in ("light", "view", "f0", "k", "c1", "tp"):
        q[key] = np.asarray(q[key], dtype=np.float64)
    n, area = np.ascontiguousarray(cells[:, :3]), np.ascontiguousarray(cells[:, 3])
    tables = flake_tables(q["sigma_rad"])
    best, out = float("inf"), None
    for _ in range(3):
        rng = np.random.default_rng(q["seed"])
        start = time.perf_counter()
        out = bake(n, area, q, tables, rng)
        best = min(best, time.perf_counter() - start)
    r = out["rgb"][:, 0]
    print(
        f"{best:.6f} {cells.shape[0]} {int(out['count'].sum())} "
        f"{r.mean():.9e} {out['mean'][:, 0].mean():.9e} {r.std() / np.sqrt(r.shape[0]):.9e}"
    )


if __name__ == "__main__":
    main()
