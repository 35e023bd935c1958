"""The time-invariant modulation: a learnt velocity field of the state relative to the goal, stable by
construction (docs/numerics.md §9).

Per block b of the state ξ = [x; θ] (the task block x when m > 0, and the joint block θ always), with
ξ̃_b = ξ_b − g_b the state relative to the goal and z the *gating state* (ξ̃_x when m > 0, else ξ̃_θ):

    f_b(ξ) = Σ_k h_k(z) A_{b,k} ξ̃_b                  (per tick: the step the field asks for)
    h_k(z) = π_k N(z; μ_k, Σ_k) / Σ_j π_j N(z; μ_j, Σ_j)
    A_{b,k} = P_b^{-1/2}-form:  A_{b,k} = L_b^{-T} (G_{b,k} − I) L_bᵀ,  G_{b,k} = expm(S_{b,k} − S_{b,k}ᵀ −
              C_{b,k} C_{b,k}ᵀ − ε I),  P_b = L_b L_bᵀ

with S strictly upper triangular, C lower triangular (free parameters) and ε > 0. The logarithmic norm of the
exponent is at most −ε, so ‖G_{b,k}‖₂ ≤ e^{−ε} for every k, and for *any* convex weights h the discrete step
y ← y + Lᵀ f = (Σ_k h_k G_k) y contracts y = L_bᵀ ξ̃_b by at least e^{−ε}: the Lyapunov function
V_b(ξ) = ξ̃_bᵀ P_b ξ̃_b falls every tick, V_b(ξ + f(ξ)) ≤ e^{−2ε} V_b(ξ), at every state, and the
continuous-time derivative 2 ξ̃ᵀ P f = 2 yᵀ(Σ h_k G_k − I) y ≤ −2(1 − e^{−ε}) V is negative too. The goal is
the only equilibrium and attracts every state (globally, geometrically): stable by construction, whatever
the data, the gating or the numbers the optimiser ends at.

Learning (:func:`fit_field`), from the demonstrations on the model's grid (numerics.md §1), each relative to
its own end point:

1. gating: a GMM on [t, z] by the MAP-EM of numerics.md §2 (equal time slices: the components are segments
   of the movement); the field uses the z-marginal only (t is forgotten);
2. P_b: minimise the mean squared hinge ``max(0, cos∠(P ξ̃, ξ̇) + 0.05)²`` over the demonstrated rows (the
   demonstrations should run downhill in V), L_b lower triangular with a positive diagonal, by L-BFGS-B;
3. A_{b,k}: minimise Σ ‖ξ̇_b − f_b(ξ)‖² over the rows (SEDS' mean-square criterion) in the parameters S, C by
   scipy's ``least_squares`` (trust-region reflective) with the exact Jacobian (the exponential's Fréchet
   derivative), started from the unconstrained least-squares fit projected onto the stable set;
4. the residual variance of each component (responsibility-weighted) is the conditional variance
   ``sighat`` from which the tick's weights W come, as in the time-indexed GMR (numerics.md §3).

The joint-space wish and the task-space wish are reconciled by Eq. 21 as in the other modes; the joint step
that results is then held to the joint block's Lyapunov decrease by :func:`lyapunov_guard`, so the closed
loop keeps the descent of V_θ whatever the task block asks.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize
from numpy.typing import ArrayLike, NDArray

from .gmm import fit_gmm

__all__ = [
    "AutonomousField",
    "AutonomousStep",
    "FieldEval",
    "autonomous_step",
    "fit_field",
    "field_eval",
    "gating",
    "lyapunov",
    "lyapunov_guard",
    "rollout",
    "DEFAULT_CONTRACTION",
    "COS_MARGIN",
    "field_section",
    "field_section_length",
    "parse_field_section",
]

#: ε·T: the slowest guaranteed contraction of V over the model's duration is e^{−2·DEFAULT_CONTRACTION}.
DEFAULT_CONTRACTION = 0.2
#: Margin of the hinge that fits P: demonstrated rows with cos∠(Pξ̃, ξ̇) above −COS_MARGIN are penalised.
COS_MARGIN = 0.05
_LOG2PI = float(np.log(2.0 * np.pi))
_TINY = 1e-300

Progress = Callable[[str], None]


@dataclass(frozen=True, eq=False)
class AutonomousField:
    """The learnt field (see the module text). Blocks: ``x`` (present when m > 0) and ``theta``.

    Gating over z (dimension p = m if m > 0 else n): ``gate_mean`` (K, p), ``gate_linv`` (K, p, p) lower
    triangular with Σ_k⁻¹ = linvᵀ linv, ``gate_lw0`` (K,) = log π_k − ½ log det(2π Σ_k). Field matrices
    ``A_x`` (K, m, m) and ``A_theta`` (K, n, n), Lyapunov factors ``L_x`` (m, m) and ``L_theta`` (n, n) (lower,
    P = L Lᵀ), residual variances ``sighat`` (K, m + n), and ``rho`` = max_k ‖G_k‖₂ over both blocks
    (≤ e^{−ε} < 1, measured)."""

    m: int
    n: int
    gate_mean: NDArray[np.float64]
    gate_linv: NDArray[np.float64]
    gate_lw0: NDArray[np.float64]
    A_x: NDArray[np.float64]
    A_theta: NDArray[np.float64]
    L_x: NDArray[np.float64]
    L_theta: NDArray[np.float64]
    sighat: NDArray[np.float64]
    eps: float
    rho: float

    @property
    def n_components(self) -> int:
        return int(self.gate_mean.shape[0])

    @property
    def d(self) -> int:
        return self.m + self.n

    @property
    def p(self) -> int:
        """Dimension of the gating state z."""
        return int(self.gate_mean.shape[1])

    def arrays(self) -> dict[str, NDArray[np.float64]]:
        """The field as named float64 arrays (for a model file; :meth:`from_arrays` reads them back)."""
        return {"gate_mean": self.gate_mean, "gate_linv": self.gate_linv, "gate_lw0": self.gate_lw0,
                "A_x": self.A_x, "A_theta": self.A_theta, "L_x": self.L_x, "L_theta": self.L_theta,
                "sighat": self.sighat, "scalars": np.array([self.m, self.n, self.eps, self.rho], dtype=float)}

    @classmethod
    def from_arrays(cls, a: dict[str, NDArray[np.float64]]) -> AutonomousField:
        """Inverse of :meth:`arrays`; ValueError (one line) when shapes disagree."""
        sc = np.asarray(a["scalars"], dtype=float)
        m, n = int(sc[0]), int(sc[1])
        f = cls(m=m, n=n, eps=float(sc[2]), rho=float(sc[3]),
                **{k: np.asarray(a[k], dtype=float) for k in ("gate_mean", "gate_linv", "gate_lw0", "A_x",
                                                              "A_theta", "L_x", "L_theta", "sighat")})
        f.check()
        return f

    def check(self) -> None:
        """ValueError unless every array has its shape, every number is finite and the gating is proper."""
        k, p = self.gate_mean.shape
        m, n = self.m, self.n
        want = {"gate_linv": (k, p, p), "gate_lw0": (k,), "A_x": (k, m, m), "A_theta": (k, n, n),
                "L_x": (m, m), "L_theta": (n, n), "sighat": (k, m + n)}
        if p != (m if m > 0 else n) or k < 1:
            raise ValueError(f"autonomous field: gating of dimension {p} with m={m}, n={n}, K={k}")
        for name, shape in want.items():
            arr = getattr(self, name)
            if arr.shape != shape:
                raise ValueError(f"autonomous field: {name} has shape {arr.shape}, expected {shape}")
        for name in ("gate_mean", "gate_linv", "gate_lw0", "A_x", "A_theta", "L_x", "L_theta", "sighat"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"autonomous field: {name} has a NaN or infinite number")
        if not np.all(self.sighat >= 0):
            raise ValueError("autonomous field: a residual variance is negative")
        if not (0 < self.eps and 0 < self.rho < 1):
            raise ValueError(f"autonomous field: eps {self.eps:g} must be > 0 and rho {self.rho:g} in (0, 1)")
        for name in ("L_x", "L_theta"):
            dg = np.diagonal(getattr(self, name))
            if not np.all(dg > 0):
                raise ValueError(f"autonomous field: {name} must have a positive diagonal")
        if not np.all(np.diagonal(self.gate_linv, axis1=1, axis2=2) > 0):  # as dsm_field_load
            raise ValueError("autonomous field: gate_linv must have a positive diagonal")

    def contraction(self) -> float:
        """max_k ‖L⁻ᵀ-frame step map‖₂ = max over both blocks and every k of ‖I + Lᵀ A_k L⁻ᵀ‖₂ (< 1: stable)."""
        out = 0.0
        for a, low in ((self.A_x, self.L_x), (self.A_theta, self.L_theta)):
            if low.shape[0] == 0:
                continue
            for ak in a:
                g = np.eye(low.shape[0]) + low.T @ ak @ np.linalg.inv(low.T)
                out = max(out, float(np.linalg.norm(g, 2)))
        return out


# ---- evaluation ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FieldEval:
    """The field at N states: gating weights ``h`` (N, K), the step ``f`` (N, d) and the paper-form variance
    ``var`` = Σ_k h_k² sighat_k (N, d)."""

    h: NDArray[np.float64]
    f: NDArray[np.float64]
    var: NDArray[np.float64]


def gating(field: AutonomousField, z: ArrayLike) -> NDArray[np.float64]:
    """h_k(z) (N, K) for gating states z (N, p), in the log domain (shifted by each row's largest term)."""
    zz = np.atleast_2d(np.asarray(z, dtype=float))
    diff = zz[:, None, :] - field.gate_mean[None, :, :]  # (N, K, p)
    u = np.einsum("kij,nkj->nki", field.gate_linv, diff)
    lw = field.gate_lw0[None, :] - 0.5 * np.einsum("nki,nki->nk", u, u)
    w = np.exp(lw - np.max(lw, axis=1, keepdims=True))
    return w / np.sum(w, axis=1, keepdims=True)


def field_eval(field: AutonomousField, xi_rel: ArrayLike) -> FieldEval:
    """The field at states relative to the goal, ξ̃ = ξ − g (N, d) or (d,)."""
    xr = np.atleast_2d(np.asarray(xi_rel, dtype=float))
    m = field.m
    z = xr[:, :m] if m > 0 else xr[:, m:]
    h = gating(field, z)
    f = np.empty_like(xr)
    f[:, :m] = np.einsum("nk,kij,nj->ni", h, field.A_x, xr[:, :m])
    f[:, m:] = np.einsum("nk,kij,nj->ni", h, field.A_theta, xr[:, m:])
    var = (h * h) @ field.sighat
    return FieldEval(h=h, f=f, var=var)


def lyapunov(low: ArrayLike, rel: ArrayLike) -> NDArray[np.float64]:
    """V = ξ̃ᵀ L Lᵀ ξ̃ = ‖Lᵀ ξ̃‖² for rows ξ̃ (N, d_b)."""
    y = np.atleast_2d(np.asarray(rel, dtype=float)) @ np.asarray(low, dtype=float)
    return np.sum(y * y, axis=1)


def lyapunov_guard(low: ArrayLike, rel: ArrayLike, f: ArrayLike, step: ArrayLike) -> tuple[NDArray[np.float64], float]:
    """Hold a joint step to the joint block's Lyapunov decrease (docs/numerics.md §9, step 6a).

    With y = Lᵀ ξ̃ (V₀ = ‖y‖²), a = Lᵀ(ξ̃ + f) (the field's own step, V_f = ‖a‖² ≤ e^{−2ε} V₀),
    b = Lᵀ(step − f) and the bound c = ½(V₀ + V_f): a step with ‖a + b‖² ≤ c is kept as it is (λ = 1);
    otherwise it becomes f + λ(step − f) with the largest λ ∈ [0, 1) for which ‖a + λ b‖² = c,
    λ = (−⟨a, b⟩ + √(⟨a, b⟩² + ‖b‖²(c − V_f))) / ‖b‖². Returns (step, λ)."""
    lo = np.asarray(low, dtype=float)
    r = np.asarray(rel, dtype=float)
    fv = np.asarray(f, dtype=float)
    st = np.asarray(step, dtype=float)
    y = r @ lo
    a = (r + fv) @ lo
    b = (st - fv) @ lo
    v0 = float(y @ y)
    vf = float(a @ a)
    c = 0.5 * (v0 + vf)
    ab = a + b
    if float(ab @ ab) <= c:
        return st.copy(), 1.0
    bb = float(b @ b)
    adb = float(a @ b)
    lam = (-adb + np.sqrt(adb * adb + bb * (c - vf))) / bb
    return fv + lam * (st - fv), float(lam)


def rollout(field: AutonomousField, start_rel: ArrayLike, n_ticks: int) -> NDArray[np.float64]:
    """The field's own discrete flow ξ̃_{k+1} = ξ̃_k + f(ξ̃_k) from each start (S, d) → (S, n_ticks + 1, d)
    (for m = 0 this is the autonomous controller's reproduction with the ideal plant)."""
    s = np.atleast_2d(np.asarray(start_rel, dtype=float))
    out = np.empty((s.shape[0], n_ticks + 1, s.shape[1]))
    out[:, 0] = s
    cur = s.copy()
    for k in range(n_ticks):
        cur = cur + field_eval(field, cur).f
        out[:, k + 1] = cur
    return out


# ---- learning --------------------------------------------------------------------------------------------
def _tril_index(d: int, strict: bool) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    return np.tril_indices(d, -1 if strict else 0)


def _expm(b: NDArray[np.float64]) -> NDArray[np.float64]:
    """exp of a stack of small matrices (..., d, d): scaling to a 1-norm ≤ 1/4, Taylor to order 12 (remainder
    below 4^-13/13! < 1e-17 relative), squaring back; einsum only, so no BLAS thread pool is woken for these
    tiny products (scipy.linalg.expm agrees to round-off; tests/test_autonomous.py)."""
    norm = float(np.max(np.sum(np.abs(b), axis=-2))) if b.size else 0.0
    sq = max(0, int(np.ceil(np.log2(norm / 0.25)))) if norm > 0.25 else 0
    a = b / (2.0**sq)
    eye = np.broadcast_to(np.eye(b.shape[-1]), b.shape)
    out = eye + a
    term = a
    for j in range(2, 13):
        term = np.einsum("...ij,...jk->...ik", term, a) / j
        out = out + term
    for _ in range(sq):
        out = np.einsum("...ij,...jk->...ik", out, out)
    return np.array(out)


def _fit_p(rel: NDArray[np.float64], vel: NDArray[np.float64]) -> NDArray[np.float64]:
    """L (lower, positive diagonal, det 1) minimising mean max(0, cos∠(P ξ̃, ξ̇) + COS_MARGIN)² over the rows."""
    d = rel.shape[1]
    keep = (np.linalg.norm(rel, axis=1) > 1e-9 * max(1.0, float(np.max(np.abs(rel))))) & \
        (np.linalg.norm(vel, axis=1) > 0)
    r, v = rel[keep], vel[keep]
    if d == 1 or r.shape[0] == 0:
        return np.eye(d)
    scale = np.sqrt(np.mean(r * r, axis=0)) + 1e-12  # work in standardised coordinates
    rs, vs = r / scale, v / scale
    il, jl = _tril_index(d, False)
    diag = il == jl

    def unpack(q: NDArray[np.float64]) -> NDArray[np.float64]:
        low = np.zeros((d, d))
        vals = q.copy()
        vals[diag] = np.exp(q[diag] - np.mean(q[diag]))  # det L = 1: P's scale is free
        low[il, jl] = vals
        return low

    def objective(q: NDArray[np.float64]) -> float:
        low = unpack(q)
        y = rs @ low  # Lᵀ ξ̃ as rows
        w = vs @ low
        cos = np.sum(y * w, axis=1) / (np.linalg.norm(y, axis=1) * np.linalg.norm(w, axis=1) + _TINY)
        hinge = np.maximum(cos + COS_MARGIN, 0.0)
        return float(np.mean(hinge * hinge) + 1e-4 * np.mean(q * q))

    q0 = np.zeros(il.size)
    res = scipy.optimize.minimize(objective, q0, method="L-BFGS-B", options={"maxiter": 300})
    q = res.x if objective(res.x) <= objective(q0) else q0
    # back to the data's coordinates: ξ̃ᵀ P ξ̃ with P = D⁻¹ Lₛ Lₛᵀ D⁻¹ (D = diag(scale)), L = D⁻¹ Lₛ, rescaled
    low = unpack(q) / scale[:, None]
    return low / np.exp(np.mean(np.log(np.diagonal(low))))


def _stable_init(phi_h: NDArray[np.float64], y: NDArray[np.float64], ydot: NDArray[np.float64], eps: float,
                 ) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Unconstrained least-squares maps D_k (ẏ ≈ Σ h_k D_k y), projected: B = log(I + D) split into its skew
    part and a symmetric part clipped to ≤ −ε (numbers for S and C)."""
    n, kk = phi_h.shape
    d = y.shape[1]
    design = (phi_h[:, :, None] * y[:, None, :]).reshape(n, kk * d)
    ridge = 1e-6 * float(np.mean(design * design)) + _TINY
    coef = np.linalg.solve(design.T @ design + ridge * np.eye(kk * d), design.T @ ydot)  # (K d, d)
    out = []
    for k in range(kk):
        dk = coef[k * d:(k + 1) * d, :].T
        try:
            bk = np.real(scipy.linalg.logm(np.eye(d) + dk))
            if not np.all(np.isfinite(bk)):
                raise ValueError
        except (ValueError, np.linalg.LinAlgError):
            bk = dk
        skew = 0.5 * (bk - bk.T)
        sym = 0.5 * (bk + bk.T)
        lam, vec = np.linalg.eigh(-sym - eps * np.eye(d))
        lam = np.maximum(lam, 1e-3 * eps)
        cc = np.linalg.cholesky((vec * lam) @ vec.T + 1e-12 * np.eye(d))
        out.append((skew, cc))
    return out


def _fit_block(h: NDArray[np.float64], rel: NDArray[np.float64], vel: NDArray[np.float64], low: NDArray[np.float64],
               eps: float, max_nfev: int) -> tuple[NDArray[np.float64], float]:
    """The matrices A_k (K, d, d) of one block and max_k ‖G_k‖₂ (see the module text)."""
    n_rows, d = rel.shape
    kk = h.shape[1]
    lt = low.T
    lti = np.linalg.inv(lt)  # L⁻ᵀ
    y = rel @ low  # rows of Lᵀ ξ̃
    ydot = vel @ low
    iu, ju = np.triu_indices(d, 1)
    il, jl = _tril_index(d, False)
    ns, nc = iu.size, il.size
    npk = ns + nc
    init = _stable_init(h, y, ydot, eps)
    q0 = np.concatenate([np.concatenate([sk[iu, ju], cc[il, jl]]) for sk, cc in init])
    scale = np.sqrt(np.mean(vel * vel)) + _TINY
    eye = np.eye(d)

    def exponent(qk: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        s = np.zeros((d, d))
        s[iu, ju] = qk[:ns]
        c = np.zeros((d, d))
        c[il, jl] = qk[ns:]
        return s - s.T - c @ c.T - eps * eye, c

    def maps(q: NDArray[np.float64]) -> NDArray[np.float64]:
        return _expm(np.stack([exponent(q[k * npk:(k + 1) * npk])[0] for k in range(kk)])) - eye

    # The residual v − Σ_k h_k A_k ξ̃ is linear in the entries of the A_k, with the same design X (N, K d),
    # X[n, (k, j)] = h_nk ξ̃_nj, for every output i. With X = QR, ‖V − X Â‖² = ‖QᵀV − RÂ‖² + ‖(I − QQᵀ)V‖²
    # (Â[(k, j), i] = A_k[i, j]): the same minimiser from K d² residuals instead of N d.
    design = (h[:, :, None] * rel[:, None, :]).reshape(n_rows, kk * d) / scale
    qmat, rmat = np.linalg.qr(design, mode="reduced")
    target = qmat.T @ (vel / scale)  # (K d, d)

    def residuals(q: NDArray[np.float64]) -> NDArray[np.float64]:
        a = lti @ maps(q) @ lt  # (K, d, d)
        ahat = np.transpose(a, (0, 2, 1)).reshape(kk * d, d)
        return (rmat @ ahat - target).reshape(-1)

    def jacobian(q: NDArray[np.float64]) -> NDArray[np.float64]:
        jac = np.empty((kk * d, d, kk * npk))
        for k in range(kk):
            bk, c = exponent(q[k * npk:(k + 1) * npk])
            dirs = []
            for t in range(ns):
                e = np.zeros((d, d))
                e[iu[t], ju[t]] = 1.0
                dirs.append(e - e.T)
            for t in range(nc):
                e = np.zeros((d, d))
                e[il[t], jl[t]] = 1.0
                dirs.append(-(e @ c.T + c @ e.T))
            # the Fréchet derivative of expm at B_k in each direction E: the upper right block of
            # expm([[B, E], [0, B]]) (one batched exponential for all directions)
            big = np.zeros((npk, 2 * d, 2 * d))
            big[:, :d, :d] = bk
            big[:, d:, d:] = bk
            big[:, :d, d:] = np.stack(dirs)
            da = lti @ _expm(big)[:, :d, d:] @ lt  # ∂A_k = L⁻ᵀ ∂G Lᵀ, (npk, d, d)
            # ∂(R Â)[r, i] = Σ_j R[r, (k, j)] ∂A_k[i, j]
            jac[:, :, k * npk:(k + 1) * npk] = np.einsum("rj,pij->rip", rmat[:, k * d:(k + 1) * d], da)
        return jac.reshape(kk * d * d, kk * npk)

    res = scipy.optimize.least_squares(residuals, q0, jac=jacobian, method="trf", max_nfev=max_nfev,
                                       x_scale="jac")
    q = res.x if res.cost <= 0.5 * float(np.sum(residuals(q0) ** 2)) else q0
    dmat = maps(q)
    rho = max(float(np.linalg.norm(eye + dk, 2)) for dk in dmat)
    return lti @ dmat @ lt, rho


def fit_field(
    positions: NDArray[np.float64],
    velocities: NDArray[np.float64],
    m: int,
    n_components: int,
    contraction: float = DEFAULT_CONTRACTION,
    reg: float = 1e-3,
    seed: int = 0,
    max_nfev: int = 60,
    progress: Progress | None = None,
) -> AutonomousField:
    """Learn the field from demonstrations on the model's grid: ``positions`` (M, T+1, d) and ``velocities``
    (M, T+1, d) per tick as :class:`dsmod.core.dataset.TrainingData` holds them, each demonstration taken
    relative to its own end point. ``n_components`` gating components; ε = ``contraction`` / T."""
    say = progress or (lambda _s: None)
    n_demo, t1, d = positions.shape
    n = d - m
    t_steps = t1 - 1
    if not contraction > 0:
        raise ValueError(f"contraction must be positive, got {contraction}")
    eps = float(contraction) / t_steps
    rel = (positions - positions[:, -1:, :]).reshape(-1, d)
    vel = velocities.reshape(-1, d)
    ticks = np.tile(np.arange(t1, dtype=float), n_demo)
    zsl = slice(0, m) if m > 0 else slice(m, d)
    z = rel[:, zsl]
    gm = fit_gmm(np.column_stack([ticks, z]), int(n_components), reg=reg, seed=seed)
    mean = gm.means[:, 1:]
    cov = gm.covs[:, 1:, 1:]
    low = np.linalg.cholesky(cov)
    linv = np.stack([scipy.linalg.solve_triangular(lk, np.eye(lk.shape[0]), lower=True) for lk in low])
    logdet = 2.0 * np.sum(np.log(np.diagonal(low, axis1=1, axis2=2)), axis=1)
    lw0 = np.log(gm.priors) - 0.5 * (z.shape[1] * _LOG2PI + logdet)
    say(f"autonomous field: gating GMM of K={gm.priors.size} on [t, z] (z of dimension {z.shape[1]}), "
        f"{gm.n_iter} EM iterations")
    probe = AutonomousField(m=m, n=n, gate_mean=mean, gate_linv=linv, gate_lw0=lw0,
                            A_x=np.zeros((mean.shape[0], m, m)), A_theta=np.zeros((mean.shape[0], n, n)),
                            L_x=np.eye(m), L_theta=np.eye(n), sighat=np.zeros((mean.shape[0], d)), eps=eps,
                            rho=0.5)
    h = gating(probe, z)
    blocks: dict[str, tuple[NDArray[np.float64], NDArray[np.float64], float]] = {}
    for name, sl in (("x", slice(0, m)), ("theta", slice(m, d))):
        if sl.stop - sl.start == 0:
            blocks[name] = (np.zeros((h.shape[1], 0, 0)), np.zeros((0, 0)), 0.0)
            continue
        lb = _fit_p(rel[:, sl], vel[:, sl])
        ab, rho_b = _fit_block(h, rel[:, sl], vel[:, sl], lb, eps, max_nfev)
        blocks[name] = (ab, lb, rho_b)
        say(f"autonomous field: block {name} ({sl.stop - sl.start} dims), max ||G_k|| = {rho_b:.6f} "
            f"(bound e^-eps = {np.exp(-eps):.6f})")
    field = AutonomousField(m=m, n=n, gate_mean=mean, gate_linv=linv, gate_lw0=lw0, A_x=blocks["x"][0],
                            A_theta=blocks["theta"][0], L_x=blocks["x"][1], L_theta=blocks["theta"][1],
                            sighat=np.zeros((mean.shape[0], d)), eps=eps,
                            rho=max(blocks["x"][2], blocks["theta"][2]))
    resid = vel - field_eval(field, rel).f
    nk = np.sum(h, axis=0)
    sighat = (h.T @ (resid * resid)) / np.maximum(nk, _TINY)[:, None]
    field = dataclasses.replace(field, sighat=sighat)
    field.check()
    return field


# ---- the blob's field section (docs/blob-format.md, version 3) --------------------------------------------
def _section_counts(k: int, m: int, n: int) -> list[tuple[str, int]]:
    p = m if m > 0 else n
    return [("gate_mean", k * p), ("gate_linv", k * p * (p + 1) // 2), ("gate_lw0", k), ("A_x", k * m * m),
            ("A_theta", k * n * n), ("L_theta", n * (n + 1) // 2), ("sighat", k * (m + n)), ("scalars", 2)]


def field_section_length(k: int, m: int, n: int, real_size: int) -> int:
    """Bytes of the field section of a blob with K = k, m, n (real_size 4 or 8)."""
    return real_size * sum(c for _, c in _section_counts(k, m, n))


def field_section(field: AutonomousField, real_size: int) -> bytes:
    """The field as the blob's section: gate means (K·p), the gating factors as packed lower triangles
    (K·p(p+1)/2, row-major), gate_lw0 (K), A_x (K·m², row-major), A_theta (K·n²), L_theta packed (n(n+1)/2),
    sighat (K·d), then ε and ρ; little-endian reals of ``real_size`` bytes."""
    k, p, m, n = field.n_components, field.p, field.m, field.n
    il, jl = np.tril_indices(p)
    tl, tj = np.tril_indices(n)
    parts = [field.gate_mean.reshape(-1), field.gate_linv[:, il, jl].reshape(-1), field.gate_lw0,
             field.A_x.reshape(-1), field.A_theta.reshape(-1), field.L_theta[tl, tj], field.sighat.reshape(-1),
             np.array([field.eps, field.rho])]
    flat = np.concatenate(parts)
    assert flat.size * real_size == field_section_length(k, m, n, real_size)
    return flat.astype("<f4" if real_size == 4 else "<f8").tobytes()


def parse_field_section(buf: bytes, k: int, m: int, n: int, real_size: int) -> AutonomousField:
    """Inverse of :func:`field_section` (the numbers in double); ValueError if ``buf`` has the wrong length or
    the field breaks a rule of :meth:`AutonomousField.check`."""
    want = field_section_length(k, m, n, real_size)
    if len(buf) != want:
        raise ValueError(f"field section of {len(buf)} bytes, expected {want}")
    flat = np.frombuffer(buf, dtype="<f4" if real_size == 4 else "<f8").astype(float)
    p = m if m > 0 else n
    got: dict[str, NDArray[np.float64]] = {}
    at = 0
    for name, count in _section_counts(k, m, n):
        got[name] = flat[at:at + count]
        at += count
    il, jl = np.tril_indices(p)
    linv = np.zeros((k, p, p))
    linv[:, il, jl] = got["gate_linv"].reshape(k, -1)
    tl, tj = np.tril_indices(n)
    lt = np.zeros((n, n))
    lt[tl, tj] = got["L_theta"]
    arrays = {"gate_mean": got["gate_mean"].reshape(k, p), "gate_linv": linv, "gate_lw0": got["gate_lw0"],
              "A_x": got["A_x"].reshape(k, m, m), "A_theta": got["A_theta"].reshape(k, n, n),
              "L_x": np.eye(m), "L_theta": lt, "sighat": got["sighat"].reshape(k, m + n),
              "scalars": np.array([m, n, got["scalars"][0], got["scalars"][1]])}
    return AutonomousField.from_arrays(arrays)


# ---- the tick's steps 1–6a (docs/numerics.md §9) ----------------------------------------------------------
@dataclass(frozen=True)
class AutonomousStep:
    """One autonomous tick before the avoidance stage and the safety clamps: the field's step ``f`` (d), the
    weights ``W`` (d, [x; θ]), Eq. 21's joint step ``dtheta_eq21`` (n), the guarded step ``dtheta`` (n) and the
    guard's λ (1: unchanged)."""

    f: NDArray[np.float64]
    W: NDArray[np.float64]
    dtheta_eq21: NDArray[np.float64]
    dtheta: NDArray[np.float64]
    lam: float


def autonomous_step(field: AutonomousField, theta: ArrayLike, x: ArrayLike, goal: ArrayLike, floor: ArrayLike,
                    jacobian: ArrayLike | None = None) -> AutonomousStep:
    """Steps 1–6a of the autonomous tick at the measured joints ``theta`` (n) with x = FK(θ) (m) and the goal
    g2 = ``goal`` (d, [x; θ]): the field at ξ − g2, W = weights(var, ``floor``) (numerics.md §3), Eq. 21 with
    the Jacobian ``jacobian`` (m, n; m > 0), the Lyapunov guard."""
    from scipy.linalg import cho_factor, cho_solve

    from .gmr import weights

    m = field.m
    th = np.asarray(theta, dtype=float)
    xi = np.concatenate([np.asarray(x, dtype=float).reshape(-1), th])
    rel = xi - np.asarray(goal, dtype=float)
    ev = field_eval(field, rel)
    f, var = ev.f[0], ev.var[0]
    w = weights(var, floor)
    if m == 0:
        return AutonomousStep(f=f, W=w, dtheta_eq21=f[m:].copy(), dtheta=f[m:].copy(), lam=1.0)
    j = np.asarray(jacobian, dtype=float)
    jtw = j.T * w[None, :m]
    a = np.diag(w[m:]) + jtw @ j
    b = w[m:] * f[m:] + jtw @ f[:m]
    dth0 = cho_solve(cho_factor(a, lower=True), b)
    dth, lam = lyapunov_guard(field.L_theta, rel[m:], f[m:], dth0)
    return AutonomousStep(f=f, W=w, dtheta_eq21=dth0, dtheta=dth, lam=lam)
