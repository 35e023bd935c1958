"""Choosing K: the criteria (BIC, its elbow, the held-out likelihood), the warning for a K at an end of the
searched range, and the range capped at the firmware's DSM_MAX_COMPONENTS (read from the header here)."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from dsmod.cli import main
from dsmod.core import limits
from dsmod.core.gmm import CRITERIA, bic_elbow, choose_k, edge_warning
from dsmod.core.train import DEFAULT_CRITERION, DEFAULT_K_RANGE, KRangeWarning, train
from repo import REPO


def header_max_components() -> int:
    text = (REPO / "firmware/include/dsm/dsm_types.h").read_text()
    return int(re.search(r"#define DSM_MAX_COMPONENTS (\d+)", text).group(1))


def clusters(k: int, n_groups: int = 4, n_per: int = 200, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """k well separated 3-D Gaussian clusters, one after the other along the first column (as components are
    along t); every cluster has rows in every group (group = row % n_groups)."""
    rng = np.random.default_rng(seed)
    centres = np.array([[6.0 * i, 3.0 * (-1) ** i, 0.5 * i] for i in range(k)])
    data = np.vstack([rng.normal(c, 0.5, (n_per, 3)) for c in centres])
    return data, np.arange(data.shape[0]) % n_groups


def test_default_range_reaches_the_firmware_maximum():
    assert limits.MAX_COMPONENTS == header_max_components()
    assert DEFAULT_K_RANGE == (2, header_max_components())
    assert DEFAULT_CRITERION in CRITERIA


def test_range_above_the_firmware_maximum_is_refused_before_training(paper1d_demos):
    top = header_max_components() + 1
    with pytest.raises(ValueError, match=rf"K range 2:{top}: the firmware takes K in 1\.\.{top - 1} "
                                         r"\(DSM_MAX_COMPONENTS\)"):
        train(paper1d_demos, k_range=(2, top))


@pytest.mark.parametrize("criterion", CRITERIA)
def test_k_at_the_top_of_the_range_warns(paper1d_demos, criterion):
    # paper1d: K=3 fits far better than K=2 by every criterion (BIC 194 vs 1009; held-out -0.09 vs -0.56 per row)
    with pytest.warns(KRangeWarning, match=r"^K=3 is the top of the searched range 2:3: .* widen the range "
                                           rf"\(the firmware takes up to {header_max_components()}\)$"):
        model = train(paper1d_demos, k_range=(2, 3), n_steps=60, criterion=criterion)
    assert model.n_components == 3
    assert model.info["k_warning"].startswith("K=3 is the top")
    sel = model.info["k_selection"]
    assert sel["criterion"] == criterion and sel["range"] == [2, 3] and set(sel["bic"]) == {"2", "3"}
    assert ("heldout" in sel) == (criterion == "heldout")


@pytest.mark.parametrize("criterion", CRITERIA)
def test_k_inside_the_range_does_not_warn(criterion):
    data, groups = clusters(3)
    fit, sel = choose_k(data, (1, 5), criterion=criterion, groups=groups)
    assert fit.n_components == sel.k and sel.at_edge == ""
    if criterion == "elbow":  # BIC 7548, 5206, 4059, 4105: the bend is at 2 or 3 (a near tie)
        assert sel.k in (2, 3) and sel.k == bic_elbow(sel.bic)
    else:
        assert sel.k == 3, sel


def test_k_at_the_bottom_of_the_range_warns():
    data, _ = clusters(2)
    _, sel = choose_k(data, (2, 4))
    assert sel.k == 2
    assert sel.at_edge.startswith("K=2 is the bottom of the searched range 2:4: BIC may prefer fewer")


def test_no_warning_at_ends_no_range_can_pass():
    kmax = header_max_components()
    assert edge_warning(kmax, list(range(2, kmax + 1)), "bic", kmax) == ""
    assert edge_warning(1, [1, 2, 3], "bic", kmax) == ""
    assert edge_warning(5, [5], "bic", kmax) == ""  # a single K is a choice, not a search
    assert edge_warning(kmax - 1, list(range(2, kmax)), "bic", kmax).startswith(f"K={kmax - 1} is the top")


def test_cli_prints_the_warning_in_one_line_even_quiet(tmp_path, demos_dir, capsys):
    rc = main(["train", str(demos_dir / "paper1d"), "-o", str(tmp_path / "m.npz"), "--k-range", "2:3",
               "--steps", "60", "-q"])
    assert rc == 0
    err = capsys.readouterr().err.splitlines()
    warn = [line for line in err if "warning" in line]
    assert len(warn) == 1 and re.fullmatch(r"dsmod: warning: K=3 is the top of the searched range 2:3: .*", warn[0])
    assert not [line for line in err if line.startswith("[train]")]  # -q: no progress


def test_cli_criterion_option(tmp_path, demos_dir):
    from dsmod.core.model import Model

    out = tmp_path / "m.npz"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert main(["train", str(demos_dir / "paper1d"), "-o", str(out), "--k-range", "2:6", "--steps", "60",
                     "--criterion", "elbow", "-q"]) == 0
    m = Model.load(out)
    assert m.info["k_selection"]["criterion"] == "elbow"
    bic = {int(k): v for k, v in m.info["k_selection"]["bic"].items()}
    assert m.n_components == bic_elbow(bic)


def test_bic_elbow():
    # falls fast to K=4, slowly after: the elbow is 4 (the lowest BIC is at 7)
    assert bic_elbow({2: 100.0, 3: 50.0, 4: 10.0, 5: 8.0, 6: 6.0, 7: 5.0}) == 4
    assert bic_elbow({2: 100.0, 3: 120.0, 4: 130.0}) == 2  # rises from the first K
    assert bic_elbow({2: 100.0, 3: 40.0, 4: 60.0}) == 3  # minimum at the second K
    assert bic_elbow({2: 100.0, 3: None, 4: 10.0, 5: 8.0, 6: 6.0, 7: 5.0}) == 4  # a skipped K is left out
    with pytest.raises(ValueError):
        bic_elbow({2: None})


def test_heldout_needs_groups():
    data, _ = clusters(2)
    with pytest.raises(ValueError, match="needs groups"):
        choose_k(data, (1, 3), criterion="heldout")
    with pytest.raises(ValueError, match="at least two groups"):
        choose_k(data, (1, 3), criterion="heldout", groups=np.zeros(data.shape[0]))


def test_heldout_scores_rows_left_out():
    # the held-out score of K is the likelihood of each group's rows under a fit to the other groups:
    # recompute it for one K with fit_gmm and log_densities (an independent path to the same number)
    from dsmod.core.gmm import fit_gmm, log_densities
    from scipy.special import logsumexp

    data, groups = clusters(2, n_groups=3)
    _, sel = choose_k(data, (2, 2), criterion="heldout", groups=groups)
    total = 0.0
    for g in range(3):
        part = fit_gmm(data[groups != g], 2)
        lp = log_densities(data[groups == g], part.means, part.covs) + np.log(part.priors)
        total += float(np.sum(logsumexp(lp, axis=1)))
    assert sel.heldout[2] == pytest.approx(total / data.shape[0], rel=1e-10)


def test_one_demonstration_heldout_falls_back_to_bic(paper1d_demos):
    msgs: list[str] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KRangeWarning)
        model = train(paper1d_demos[:1], k_range=(2, 4), n_steps=60, criterion="heldout", progress=msgs.append)
    assert model.info["k_selection"]["criterion"] == "bic"
    assert "one demonstration: nothing to hold out, K by BIC" in msgs
