"""The comparison machinery of make tables on a small synthetic camera (fast), and the report."""
from pathlib import Path

import numpy as np
import pytest

from kbref import compute
from kbref.compare.common import report
from kbref.compare.studies import comparison
from kbref import forward, vectors
from kbref.observations import Nominal
from kbref.synthetic import synthetic_observations


@pytest.mark.slow
def test_comparison_rows_are_complete_and_consistent():
    p, tm = vectors.lens_params("fisheye180", "p9")
    obs = synthetic_observations(lambda X: compute.project(X, p), np.radians(45), (1280, 960),
                                 Nominal("equidistance", 330.0, 90.0), n_views=8, seed=4, noise_px=0.1)
    res = {}
    rows = comparison.compare_camera(obs, wide=True, log=lambda s: None, kbref_results=res, include_splined=False)
    by = {r["model"]: r for r in rows}
    for name in ("kbref delta8", "kbref p6", "kbref p9", "kbref p23", "OpenCV fisheye (KB4)",
                 "OpenCV standard (k1,k2,p1,p2)", "mrcal OPENCV4", "mrcal OPENCV8"):
        assert name in by, name
        assert by[name]["status"] == "ok" or by[name]["status"].startswith(("failed", "diverged")), by[name]["status"]
    # same model, different implementations: same minimum (KB4 ≡ p9, OPENCV4 ≡ δ8) — or, for
    # OpenCV's fisheye, a row that says it diverged (it does on these synthetic views: its
    # initialisation asserts in InitExtrinsics, or returns poses it cannot recover from)
    cvrow = by["OpenCV fisheye (KB4)"]
    assert abs(cvrow["rms_px"] - by["kbref p9"]["rms_px"]) < 1e-6 or cvrow["status"].startswith(("diverged", "failed"))
    assert abs(by["mrcal OPENCV4"]["rms_px"] - by["kbref delta8"]["rms_px"]) < 1e-6
    # the data are p9 + noise σ = 0.1 px per coordinate: p9's RMS ≈ 0.1·√2, held-out alike
    assert by["kbref p9"]["rms_px"] == pytest.approx(0.1 * np.sqrt(2), rel=0.15)
    assert by["kbref p9"]["heldout_rms_px"] == pytest.approx(0.1 * np.sqrt(2), rel=0.3)


def test_report_header_has_date_versions_and_times(tmp_path):
    (tmp_path / "table1.md").write_text("# Table 1\n\nbody\n")
    report.write(tmp_path, {"table1": 1.5}, {}, 2.0, quick=True)
    text = (tmp_path / "REPORT.md").read_text().splitlines()
    assert text[0].startswith("# kbref report")
    head = "\n".join(text[:8])
    for word in ("date:", "kbref", "OpenCV (Python wheel)", "OpenCV (C++, Debian) 4.6", "mrcal", "GNU Octave",
                 "wall time: table1 1.5 s", "QUICK"):
        assert word in head, word


def test_toolbox_parity_table(tmp_path):
    from kbref.compare.paper import toolbox_parity as toolbox_table
    toolbox_table.write(tmp_path, log=lambda s: None)
    rows = [ln for ln in (tmp_path / "toolbox_parity.md").read_text().splitlines() if ln.startswith("| ")][1:]
    assert len(rows) == 15
    assert any("artefact" in r for r in rows)          # the fish6 principal point is named


def test_docs_figures_come_only_from_this_run(tmp_path):
    # a QUICK run's figure left in results/ must never replace the committed docs figure
    import os
    import time
    from kbref.compare.common import report
    figs = tmp_path / "results" / "figures"
    figs.mkdir(parents=True)
    (figs / "fig6.png").write_bytes(b"old quick run")
    os.utime(figs / "fig6.png", (time.time() - 100, time.time() - 100))
    start = time.time() - 1
    (figs / "atlas.png").write_bytes(b"this run")
    copied = report.copy_doc_figures(tmp_path / "results", tmp_path / "docs", since=start)
    assert copied == ["atlas.png"] and not (tmp_path / "docs" / "fig6.png").exists()
    assert (tmp_path / "docs" / "atlas.png").read_bytes() == b"this run"


def test_a_background_part_writes_what_it_writes_in_the_foreground(tmp_path, monkeypatch, capsys):
    # make tables runs the Section 5.3 part beside the others (kbref.compare.tables.BACKGROUND): the same
    # files as when it runs in turn, its timing in the report, and its error is make tables' error
    import os
    blas = {v: os.environ.get(v) for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    from kbref.compare import tables                  # sets one BLAS thread for the processes it starts:
    for v, old in blas.items():                 # not for the other tests' subprocesses
        if old is None:
            os.environ.pop(v, None)
        else:
            os.environ[v] = old
    from kbref.errors import DegenerateError
    fg, bg = tmp_path / "fg", tmp_path / "bg"
    assert tables.main(["--quick", "1", "--only", "table1", "toolbox", "--results", str(fg)]) == 0
    monkeypatch.setattr(tables, "BACKGROUND", ("table1",))
    assert tables.main(["--quick", "1", "--only", "table1", "toolbox", "--results", str(bg)]) == 0
    assert "in the background" in capsys.readouterr().out
    for name in ("table1.md", "table1.csv"):
        assert (fg / name).read_text() == (bg / name).read_text()
    assert "table1 " in (bg / "REPORT.md").read_text()

    def broken(results, quick, log):
        raise DegenerateError("made to fail")
    parts = tuple((k, t, broken if k == "table1" else m, q) for k, t, m, q in tables.PARTS)
    monkeypatch.setattr(tables, "PARTS", parts)
    assert tables.main(["--quick", "1", "--only", "table1", "toolbox", "--results", str(tmp_path / "x")]) == 2
    assert "error in table1: made to fail" in capsys.readouterr().err


@pytest.mark.slow
def test_an_opencv_assertion_is_diagnosed_and_the_run_without_its_view_shown():
    # issue #27: OpenCV 4.10's fisheye calibration asserts in InitExtrinsics on these synthetic views
    # (its own start), and said on no view. The comparison names the views whose removal lets it run,
    # shows the run without the first, and a run seeded with kbref's p9; OpenCV itself, called here,
    # confirms each: it asserts on all the views, runs without the named one, and seeded reaches
    # kbref p9's minimum (KB4 ≡ p9 below 90°)
    from kbref.compare.peers.opencv_fisheye import OpenCVFisheyePython
    p, tm = vectors.lens_params("fisheye180", "p9")
    obs = synthetic_observations(lambda X: compute.project(X, p), np.radians(70), (1280, 960),
                                 Nominal("equidistance", 330.0, 90.0), n_views=30, grid=(10, 7), spacing=0.05,
                                 seed=3, noise_px=0.2)
    rows = comparison.compare_camera(obs, held_out_ids=[], wide=True, log=lambda s: None, include_splined=False)
    by = {r["model"]: r for r in rows}
    first = by["OpenCV fisheye (KB4)"]
    assert first["status"].startswith("failed") and "InitExtrinsics" in first["status"]
    assert "leaving out any one of these views lets it run: " in first["status"]
    named = first["status"].split("lets it run: ")[1].split(",")[0].split(" and")[0].strip()
    without = by[f"OpenCV fisheye (KB4) without view {named}"]
    with pytest.raises(Exception, match="InitExtrinsics"):
        OpenCVFisheyePython.calibrate(obs, recompute_extrinsic=True, max_iter=200, eps=1e-14)
    direct = OpenCVFisheyePython.calibrate(obs.subset([v.id for v in obs.views if v.id != named]),
                                           recompute_extrinsic=True, max_iter=200, eps=1e-14)
    assert without["status"] == "ok" and abs(without["rms_px"] - direct.rms_px) < 1e-12
    seeded = by["OpenCV fisheye (KB4) seeded by kbref p9 (CALIB_USE_INTRINSIC_GUESS)"]
    assert seeded["status"] == "ok" and abs(seeded["rms_px"] - by["kbref p9"]["rms_px"]) < 1e-6


def test_the_opening_table_has_a_row_for_every_number_the_paper_prints(tmp_path):
    """43 result numbers: Table 1 (5 × 4), Table 2 (2 × 4), Table 3 (2 × 3), and Section 5's nine in
    the text (two additional-image RMS values each for Sony and ORIFL, four backward-model errors,
    the 0.45 px centroid bias). The transcriptions live once (reference/fits.py for Table 1,
    compare/common/paper_values.py for the rest); every one of their values is a row here, and no
    row is without a paper value. Agreement is by the paper's rounding: checked on
    values constructed to sit just inside and outside it."""
    from kbref.compare.common import paper_values as PV
    from kbref.compare.paper import numbers
    from kbref.fits import TABLE1_PAPER
    rows = numbers.paper_numbers(tmp_path)                       # no results: every row still listed
    assert len(rows) == 43
    printed = [v for proj in TABLE1_PAPER.values() for v in proj.values()]
    printed += [v for table in (PV.TABLE2, PV.TABLE3, PV.ADDITIONAL_IMAGE) for cam in table.values() for v in cam.values()]
    printed += list(PV.TABLE2_BACKWARD.values()) + list(PV.TABLE3_BACKWARD.values()) + [PV.CENTROID_BIAS]
    assert sorted(r["paper"] for r in rows) == sorted(printed)
    assert all(r["note"] for r in rows if r.get("camera") in ("Sony", "Watec", "ORIFL"))
    assert numbers.agrees("0.061", 0.0606) and not numbers.agrees("0.061", 0.0602)
    assert numbers.agrees("2.1e-5", 2.14e-5) and not numbers.agrees("2.1e-5", 7.3e-6)
    assert numbers.agrees("69", 68.58) and numbers.agrees("0.0", 0.029) and numbers.agrees("1.80", 1.7974) and not numbers.agrees("1.80", 1.794)
    md = numbers.markdown(tmp_path)
    assert md.count("\n| Table 1 |") == 20 and "camera not available" in md


def test_the_restart_outcome_says_what_each_restart_reached(tmp_path):
    """Table 2's minimum test (compare/paper/table2.py) on made-up restarts: counts of restarts at,
    above and below the fit's RMS by the stated tolerance, and a fit some restart beats is not
    called a minimum — in table2's clause and in the opening table's note."""
    import json
    from kbref.compare.common.experiments import SAME_MINIMUM_PX as tol, restart_outcome
    from kbref.compare.paper import numbers
    at = {"n": 3, "result_rms_px": 0.05, "rms_px": [0.05, 0.05 + tol / 2, 0.06], "lowest_px": 0.05}
    below = {"n": 2, "result_rms_px": 0.05, "rms_px": [0.05, 0.04], "lowest_px": 0.04}
    ok, text = restart_outcome({"p9": at})
    assert ok and "p9 2 of 3 at the fit's RMS" in text and "1 stopped at a higher minimum (0.060000 px)" in text
    assert "none went below" in text
    ok, text = restart_outcome({"p9": at, "p23": below})
    assert not ok and "p23 1 of 2 at the fit's RMS" in text and "1 went BELOW it (0.040000 px)" in text
    (tmp_path / "table2_restarts.json").write_text(json.dumps({"p9": at, "p23": below}))
    note = numbers._notes(tmp_path)[("Table 2", "RMS residual, Cosmicar, p9 (px)")]
    assert "NOT all minima" in note
    (tmp_path / "table2_restarts.json").unlink()
    assert "not tested in this run" in numbers._notes(tmp_path)[("Table 2", "RMS residual, Cosmicar, p9 (px)")]


def test_restarts_return_to_the_truth_on_exact_data():
    """compare/paper/table2.restarts on noise-free synthetic views: mathematics — the truth has RMS 0, so
    every perturbed restart of p9 and of p23 (its regauged stage) must come back to a zero-cost fit."""
    from kbref import calibration
    from kbref.compare.paper import table2
    for model in ("p9", "p23"):
        p, tm = vectors.lens_params("fisheye180", model)
        obs = synthetic_observations(lambda X: compute.project(X, p), np.radians(70), (1280, 960),
                                     Nominal("equidistance", 330.0, 90.0), n_views=6, seed=5)
        cal = calibration.calibrate(obs, model)
        study = table2.restarts(obs, cal, n=2)
        assert cal.rms_px < 1e-8 and max(study["rms_px"]) < 1e-8, (model, cal.rms_px, study["rms_px"])


def test_figure_legibility_check_finds_what_a_reader_trips_over():
    """compare/common/plotting.legibility on figures made here to have each fault, and one without."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from kbref.compare.common.plotting import legibility
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    assert legibility(fig) == ["'axes 0': no x-axis label", "'axes 0': no y-axis label"]
    ax.set_xlabel("θ (°)")
    ax.set_ylabel("error (px)")
    ax.plot([0, 1], [1, 0], label="b")
    ax.legend(loc="upper center")
    assert legibility(fig) == []
    ax.legend(loc=(0.0, -0.05))                                   # over the x tick labels
    assert any("covers the tick label" in p for p in legibility(fig))
    fig.suptitle("a title far too long for this canvas " * 6)
    assert any("leaves the canvas" in p for p in legibility(fig))
    plt.close("all")


def test_legibility_check_finds_arrows_texts_and_unlabelled_images():
    """The checks added for issue #32's figures, each on a figure made here to have the fault: a
    quiver whose arrows leave the axes, one whose arrows are longer than their spacing (a tangle),
    a text placed off the canvas (2-D and 3-D), an image panel without axis labels; and
    ``fitting_scale``'s scale passes both arrow checks on the same data (mathematics: its rule)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from kbref.compare.common.plotting import fitting_scale, legibility, vector_panel

    def quiver(scale):
        fig, ax = plt.subplots()
        g = np.stack(np.meshgrid(np.arange(10, 100, 10.0), np.arange(10, 100, 10.0)), -1).reshape(-1, 2)
        v = np.column_stack([np.ones(len(g)), np.zeros(len(g))])                  # 1 unit to the right
        ax.quiver(g[:, 0], g[:, 1], scale * v[:, 0], scale * v[:, 1], angles="xy", scale_units="xy", scale=1)
        ax.set_xlim(0, 100), ax.set_ylim(0, 100), ax.set_xlabel("u"), ax.set_ylabel("v")
        return fig, g, v
    fig, g, v = quiver(5.0)                        # 5 units long, 10 apart, the last column's tips at 95
    assert legibility(fig) == []
    fig, *_ = quiver(15.0)                         # 15 long: tips beyond 100, and longer than the spacing
    probs = legibility(fig)
    assert any("9 arrow(s) leave the axes" in p for p in probs) and any("a tangle" in p for p in probs)
    assert fitting_scale(g, v, (100, 100)) == 5.0  # 0.8 × 10 = 8, the tips' room 10 → the nice 5
    fig, ax = plt.subplots()
    vector_panel(ax, g, v * 3.0, "px", "t", (100, 100))             # 3 long: 0.8 × 10 / 3 = 2.7, room 10 / 3 → 2
    assert legibility(fig) == [] and "×2" in ax.get_title()
    fig, ax = plt.subplots()
    ax.imshow(np.zeros((4, 4)))
    assert legibility(fig) == ["'axes 0': no x-axis label", "'axes 0': no y-axis label"]
    ax.axis("off")
    ax.text(5.0, 2.0, "a label beyond the right edge", transform=ax.transAxes)
    assert legibility(fig) == ["the text 'a label beyond the right edge' leaves the canvas"]
    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    ax.plot([0, 1], [0, 1], [0, 1])
    ax.set_axis_off()
    ax.text(0.5, 0.5, 0.5, "inside")
    assert legibility(fig) == []
    ax.text(40.0, 40.0, 0.5, "far outside")
    assert legibility(fig) == ["the text 'far outside' leaves the canvas"]
    plt.close("all")


def test_every_docs_figure_passes_the_legibility_check(tmp_path):
    """The teaching figures of docs/figures (make docs), drawn here into a scratch folder and
    checked as laid out; REPORT.md's figures are checked by every make tables run (its last part)."""
    from kbref.compare import docs_figures
    from kbref.compare.common import plotting
    plotting.CHECKED.clear()
    docs_figures.main(["--out", str(tmp_path)])
    assert set(Path(p).name for p in plotting.CHECKED) == set(docs_figures.FIGURES)
    assert {Path(p).name: v for p, v in plotting.CHECKED.items() if v} == {}


def test_comparison_says_which_views_it_fitted():
    # comparison.md under each camera: the views fitted and held out (counted here from the fixture's
    # own split), and, for Table 2's cameras, that Table 2 fits them all
    from kbref.compare.common.experiments import load_fixture, split_views
    obs = load_fixture("bouguet-detected")
    train, test = split_views(obs, obs.held_out or None)
    line = comparison.views_line(obs, train, table2=True)
    assert line.startswith(f"Fitted to {len(train.views)} of the {len(obs.views)} views ({train.n_points} of "
                           f"{obs.n_points} points); held out: {len(test.views)} (")
    assert all(v.id in line for v in test.views[:4]) and f"Table 2 fits all {len(obs.views)}" in line
    one = load_fixture("heikkila-cosmicar")
    assert comparison.views_line(one, one, table2=True) == f"Fitted to the one view ({one.n_points} points); none held out."


@pytest.mark.parametrize("size", [(1024, 768), (640, 900), (1600, 600)])
def test_the_residual_figure_fits_any_image_shape(tmp_path, size):
    # kbref residuals / kbref compare draw their figure for whatever image a user has: wide, 4:3 or
    # portrait, it passes the legibility check (labels and titles inside the canvas, arrows inside)
    from kbref import calibration, compute, vectors
    from kbref.compare.common import plotting
    from kbref.observations import Nominal
    p, tm = vectors.lens_params("fisheye180", "p9")
    obs = synthetic_observations(lambda X: compute.project(X, p), np.radians(60), size, Nominal("equidistance", 330.0, 90.0),
                                 n_views=4, seed=2, noise_px=0.1)
    cal = calibration.calibrate(obs, "p6")
    plotting.CHECKED.clear()
    plotting.residual_figure(obs, cal, tmp_path / "r.png", "test")
    assert plotting.CHECKED == {str(tmp_path / "r.png"): []}



def test_the_residual_figure_stays_bounded_for_an_extreme_image_shape(tmp_path):
    # image sides may be anything in 1 … 100000 (docs/exit-status.md): a 1024 × 60000 image must not
    # make a 300-inch figure; the panels keep a bounded shape and the figure passes the check
    from PIL import Image
    from kbref import calibration, compute, vectors
    from kbref.compare.common import plotting
    from kbref.observations import Nominal
    p, tm = vectors.lens_params("fisheye180", "p9")
    obs = synthetic_observations(lambda X: compute.project(X, p), np.radians(60), (1280, 960),
                                 Nominal("equidistance", 330.0, 90.0), n_views=4, seed=2, noise_px=0.1)
    cal = calibration.calibrate(obs, "p6")
    for k, size in enumerate(((1024, 60000), (60000, 64))):
        obs.image_size = size
        plotting.CHECKED.clear()
        plotting.residual_figure(obs, cal, tmp_path / f"r{k}.png", "test")
        assert plotting.CHECKED == {str(tmp_path / f"r{k}.png"): []}
        assert max(Image.open(tmp_path / f"r{k}.png").size) < 2000
