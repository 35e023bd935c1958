"""Training: demonstrations → resampled, differentiated data (numerics.md §1) → GMM by MAP-EM (§2) → Model.

Every demonstration is used (none is dropped silently): a demonstration that cannot be used is an error.
The firmware's limits (:mod:`dsmod.core.limits`) are checked before anything is allocated: K at most
DSM_MAX_COMPONENTS, T in 1..DSM_BLOB_MAX_T ticks (whether given or from the durations: a demonstration with a
long gap makes a long T), the tick within DSM_BLOB_MIN_TICK..DSM_BLOB_MAX_TICK; the trained model is
validated as the loader would (``Model.validate``).
Velocity dimensions whose data variance is zero (a joint that never moves) get the variance floor
``gmm.MIN_VAR`` in ``var_data`` and in the EM prior, so that the exported variance floor stays positive.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable, Sequence

import numpy as np

from . import modulation as modes
from .dataset import TrainingData, _as_robot, check_limits, default_n_steps, training_data
from .demos import Demonstration
from .gmm import CRITERIA, Criterion, GmmFit, Init, KSelection, choose_k, fit_gmm
from .gmr import VARIANCE_MODES, Variance
from .limits import MAX_COMPONENTS
from .model import Model, Modulation
from .robot import Robot

__all__ = ["train", "training_data", "TrainingData", "default_n_steps", "check_limits", "KRangeWarning",
           "DEFAULT_K_RANGE", "DEFAULT_CRITERION"]

Progress = Callable[[str], None]
DEFAULT_K_RANGE = (2, MAX_COMPONENTS)  # the search reaches the firmware's maximum
DEFAULT_CRITERION: Criterion = "elbow"  # README "Choosing K": as good as BIC, a third of its K
log = logging.getLogger("dsmod.train")


class KRangeWarning(UserWarning):
    """The chosen K is at an end of the searched range (a wider range might give another K)."""


def train(
    demos: Sequence[Demonstration],
    n_components: int | None = None,
    k_range: tuple[int, int] = DEFAULT_K_RANGE,
    n_steps: int | None = None,
    robot: Robot | str | None = None,
    seed: int = 0,
    tick: float = 0.01,
    init: Init = "slices",
    variance: Variance = "paper",
    modulation: Modulation = "velocity",
    eps_rel: float = 1e-4,
    reg: float = 1e-3,
    progress: Progress | None = None,
    tol: float = 1e-8,
    max_iter: int = 500,
    criterion: Criterion = DEFAULT_CRITERION,
    progress_every: int = 25,
) -> Model:
    """Train a model from demonstrations (all of them are used).

    ``robot`` may be a name (``"hoap2"``) or a :class:`Robot`; without one the model is joint-only (m = 0)
    and the demonstrations must carry no x. With ``n_components=None`` K is chosen over the inclusive
    ``k_range`` (at most 1..DSM_MAX_COMPONENTS) by ``criterion``: ``"bic"`` the lowest BIC, ``"elbow"`` the
    BIC curve's elbow, ``"heldout"`` the best log-likelihood of each demonstration left out of the fit
    (:func:`dsmod.core.gmm.choose_k`; README "Choosing K" has what each picks on the shipped sets). A K at an
    end of the range (other than 1 and DSM_MAX_COMPONENTS) gives a :class:`KRangeWarning`, also kept in
    ``model.info["k_warning"]``. Progress (the data, EM per K, the criterion per K, the choice) goes to
    ``progress`` as one-line messages, or, without it, to the ``logging`` logger ``"dsmod.train"`` at INFO;
    ``progress_every``: EM iterations between two messages of one fit (0: only each fit's summary line).
    """
    say: Progress = progress if progress is not None else log.info
    if progress_every < 0:
        raise ValueError(f"progress_every must be >= 0, got {progress_every}")
    every = progress_every if progress_every > 0 else max_iter + 1  # no fit reaches it: its summary only
    mode = _check_options(n_components, k_range, n_steps, tick, variance, modulation, eps_rel, criterion)
    rob = _as_robot(robot)
    data = training_data(demos, n_steps, rob, tick)
    say(f"{len(demos)} demonstrations, T={data.n_steps} ticks, {data.rows.shape[0]} rows of "
        f"dimension {data.rows.shape[1]} (m={data.m}, n={data.n})")
    fit, sel = _fit_time_gmm(data, len(demos), n_components, k_range, criterion, say, reg=reg, tol=tol,
                             max_iter=max_iter, init=init, seed=seed, every=every)
    info = _train_info(demos, data, fit, sel, k_range, init, seed)
    field = None
    if mode.training_input == "state":
        # the learnt field of the state (numerics.md §9) with the time GMM's K; the time GMM stays in the model
        # (the blob's tables, the weights' floor, the other modes)
        from .autonomous import fit_field

        field = fit_field(data.positions, data.velocities, data.m, fit.priors.size, reg=reg, seed=seed,
                          progress=say)
    model = Model(
        autonomous=field,
        priors=fit.priors,
        means=fit.means,
        covs=fit.covs,
        n_steps=data.n_steps,
        m=data.m,
        n=data.n,
        start=data.start,
        end=data.end,
        var_data=data.var_data,
        tick=float(tick),
        robot=rob,
        variance=variance,
        modulation=modulation,
        eps_rel=float(eps_rel),
        reg=float(reg),
        log_likelihood=fit.log_likelihood / fit.n_samples,
        bic=fit.bic,
        info=info,
        # the coordinates' names and units of named CSV columns (x: the robot's task positions, in m)
        names=None if demos[0].names is None else (*(f"x{i}" for i in range(data.m)), *demos[0].names),
        units=None if demos[0].names is None else ("m",) * data.m + (demos[0].units or ("",) * data.n),
    )
    model.validate()  # never write a model the loader would reject
    return model


def _check_options(n_components: int | None, k_range: tuple[int, int], n_steps: int | None, tick: float,
                   variance: Variance, modulation: Modulation, eps_rel: float,
                   criterion: Criterion) -> modes.ModulationMode:
    """The settings of :func:`train` checked before anything is allocated; returns the modulation's mode."""
    if variance not in VARIANCE_MODES:
        raise ValueError(f"variance must be one of {VARIANCE_MODES}, got {variance!r}")
    mode = modes.get(modulation)
    if mode.training_input not in ("time", "state"):
        raise ValueError(f"modulation {modulation!r} needs a GMM on {mode.training_input!r}: training makes one "
                         "on time (numerics.md §1) and the field of the state (numerics.md §9) only")
    if criterion not in CRITERIA:
        raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
    check_limits(n_components=n_components, k_range=None if n_components is not None else (k_range[0], k_range[1]),
                 n_steps=n_steps, tick=tick)
    if not eps_rel > 0:
        raise ValueError(f"eps_rel must be positive, got {eps_rel}")
    return mode


def _fit_time_gmm(data: TrainingData, n_demos: int, n_components: int | None, k_range: tuple[int, int],
                  criterion: Criterion, say: Progress, *, reg: float, tol: float, max_iter: int, init: Init,
                  seed: int, every: int) -> tuple[GmmFit, KSelection | None]:
    """The GMM on time: of ``n_components``, or with K chosen over ``k_range`` by ``criterion`` (then also the
    selection; a K at an end of the range warns, as from :func:`train`'s caller)."""
    sel: KSelection | None = None
    fit: GmmFit
    if n_components is None:
        crit: Criterion = criterion
        if crit == "heldout" and n_demos < 2:
            say("one demonstration: nothing to hold out, K by BIC")
            crit = "bic"
        groups = np.repeat(np.arange(n_demos), data.n_steps + 1)
        fit, sel = choose_k(data.rows, (int(k_range[0]), int(k_range[1])), progress=say, criterion=crit,
                            groups=groups if crit == "heldout" else None, k_max=MAX_COMPONENTS, reg=reg, tol=tol,
                            max_iter=max_iter, init=init, seed=seed, progress_every=every)
        if sel.at_edge:
            warnings.warn(sel.at_edge, KRangeWarning, stacklevel=3)  # 3: the warning names train's caller
    else:
        fit = fit_gmm(data.rows, int(n_components), reg=reg, tol=tol, max_iter=max_iter, init=init, seed=seed,
                      progress=say, progress_every=every)
    return fit, sel


def _train_info(demos: Sequence[Demonstration], data: TrainingData, fit: GmmFit, sel: KSelection | None,
                k_range: tuple[int, int], init: Init, seed: int) -> dict[str, object]:
    """``Model.info`` of a trained model: the data, the fit, the K search and its choice."""
    info: dict[str, object] = {
        "n_demos": len(demos),
        "sources": [d.source for d in demos],
        "durations": [round(d.duration, 9) for d in demos],
        "n_rows": int(data.rows.shape[0]),
        "k_search": {} if sel is None else {str(k): v for k, v in sel.bic.items()},
        "n_iter": fit.n_iter,
        "converged": fit.converged,
        "objective": [float(fit.objective[0]), float(fit.objective[-1])],
        "init": init,
        "seed": int(seed),
    }
    if sel is not None:
        info["k_selection"] = {"criterion": sel.criterion, "range": [int(k_range[0]), int(k_range[1])],
                               **sel.table()}
        if sel.at_edge:
            info["k_warning"] = sel.at_edge
    return info
