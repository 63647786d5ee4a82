"""REPORT.md's opening tables: every result number the paper prints, and every result claim it
makes, beside what kbref measures (issue #32).

Numbers: each row is one number as the paper prints it (Tables 1–3 and Section 5's text), our
value read from the results that ``make tables`` wrote, whether the two agree **by the paper's own
rounding** (ours rounded to the decimals, or the significant digits, the paper prints), and one
line: why they differ, measured, or "unexplained", or "camera not available" (kbref has Heikkilä's
Cosmicar data but not the Sony, Watec or ORIFL images). Claims: each result claim of the paper with
its outcome here — holds, does not hold, not testable here — and the evidence, computed from the
same results. tests/test_report.py checks that every number the paper prints has a row.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from kbref import models, projections
from kbref.fits import TABLE1_PAPER, agrees_with_printed
from ..common import paper_values as PV
from ..common.experiments import restart_outcome

TABLE2_PAPER, TABLE2_BACKWARD = PV.TABLE2, PV.TABLE2_BACKWARD
TABLE3_PAPER, TABLE3_BACKWARD = PV.TABLE3, PV.TABLE3_BACKWARD

#: Table 1's rows (1)–(5) are these projections (Section 3, Eqs. 1–5); the tables as printed are
#: transcribed once, where each part of ``make tables`` uses them.
PROJECTIONS = projections.PROJECTIONS
TABLE1_MODELS = tuple(TABLE1_PAPER["perspective"])          # M1, M2, P3, P9: the table's columns
TABLE2_MODELS = models.names()                               # δ8, p6, p9, p23
TABLE3_MODELS = models.names(generic=True)                   # p6, p9, p23
#: Section 5's numbers in the text beside the tables: (where, what, as printed, camera). The backward-model
#: errors and the centroid bias come from the transcriptions above.
TEXT_NUMBERS = (
    ("§5.1", "Sony: RMS projection error of an additional image, p23 (px)", PV.ADDITIONAL_IMAGE["Sony"]["p23"], "Sony"),
    ("§5.1", "Sony: RMS projection error of an additional image, p9 (px)", PV.ADDITIONAL_IMAGE["Sony"]["p9"], "Sony"),
    ("§5.1", "Cosmicar: backward-model error of p23, maximum displacement (px)", TABLE2_BACKWARD["Cosmicar"], "Cosmicar"),
    ("§5.1", "Sony: backward-model error of p23, maximum displacement (px)", TABLE2_BACKWARD["Sony"], "Sony"),
    ("§5.2", "ORIFL: RMS projection error of an additional image, p23 (px)", PV.ADDITIONAL_IMAGE["ORIFL"]["p23"], "ORIFL"),
    ("§5.2", "ORIFL: RMS projection error of an additional image, p9 (px)", PV.ADDITIONAL_IMAGE["ORIFL"]["p9"], "ORIFL"),
    ("§5.2", "Watec: backward-model error of p23 within the circular image, maximum (px)", TABLE3_BACKWARD["Watec"], "Watec"),
    ("§5.2", "ORIFL: backward-model error of p23 within the circular image, maximum (px)", TABLE3_BACKWARD["ORIFL"], "ORIFL"),
    ("§5.3", "RMS distance between the projected circles' centroids and the projected centres (px)",
     PV.CENTROID_BIAS, "synthetic"),
)
NOT_AVAILABLE = "camera not available: kbref has no data of this camera"
MODEL_NAME = {"delta8": "δ8", "p6": "p6", "p9": "p9", "p23": "p23"}


def _csv(results: Path, name: str) -> list[dict]:
    path = results / name
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _float(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return None


def agrees(paper: str, ours: float | None) -> bool | None:
    """Ours rounds to the number as the paper prints it — to its decimals ("0.33": 2), or, for a
    power of ten, to its significant digits ("2.1e-5") — by ``fits.agrees_with_printed``, the rule
    Table 1 uses; None when we have no value."""
    if ours is None or not math.isfinite(ours):
        return None
    return agrees_with_printed(ours, paper)


def _fmt(x) -> str:
    if x is None:
        return "—"
    if x == 0:
        return "0"
    return f"{x:.3g}" if abs(x) >= 1e-3 else f"{x:.2e}"


def paper_numbers(results: Path) -> list[dict]:
    """One row per number the paper prints: where, what, paper (as printed), ours, agree, note, link."""
    rows = []
    t1 = {(r["projection"], r["model"]): _float(r["max_error_px"]) for r in _csv(results, "table1.csv")}
    for i, proj in enumerate(PROJECTIONS, 1):
        for model in TABLE1_MODELS:
            paper = TABLE1_PAPER[proj][model]
            ours = t1.get((proj, model))
            rows.append(dict(where="Table 1", what=f"max approximation error, projection ({i}) {proj}, {model} (px)",
                             paper=paper, ours=ours, link="table1.md"))
    t2 = {(r["camera"], r["model"]): _float(r["rms_px"]) for r in _csv(results, "table2.csv")
          if r["centroid_correction"] == "True" and r["step4"] == "staged"}
    for cam, values in TABLE2_PAPER.items():
        for model in TABLE2_MODELS:
            paper = values[model]
            rows.append(dict(where="Table 2", what=f"RMS residual, {cam}, {MODEL_NAME[model]} (px)", paper=paper,
                             ours=t2.get((cam, model)) if cam == "Cosmicar" else None, link="table2.md", camera=cam))
    for cam, values in TABLE3_PAPER.items():
        for model in TABLE3_MODELS:
            paper = values[model]
            rows.append(dict(where="Table 3", what=f"RMS residual, {cam}, {model} (px)", paper=paper, ours=None,
                             link="table3.md", camera=cam))
    back = {r["camera"]: _float(r["max_displacement_px"]) for r in _csv(results, "backward_error_table2.csv")}
    bias = None
    if (results / "centroid_bias.json").exists():
        bias = json.loads((results / "centroid_bias.json").read_text()).get("rms_bias_px")
    for where, what, paper, cam in TEXT_NUMBERS:
        ours = {"Cosmicar": back.get("Cosmicar"), "synthetic": bias}.get(cam)
        rows.append(dict(where=where, what=what, paper=paper, ours=ours, camera=cam,
                         link="table2.md" if cam == "Cosmicar" else "fig6.md" if cam == "synthetic" else "table3.md"))
    notes = _notes(results)
    for r in rows:
        r["agree"] = agrees(r["paper"], r["ours"])
        if r.get("camera") in ("Sony", "Watec", "ORIFL"):
            r["note"] = NOT_AVAILABLE
        else:
            r["note"] = "" if r["agree"] else notes.get((r["where"], r["what"]), "unexplained")
    return rows


def _notes(results: Path) -> dict:
    """The measured explanation of each difference that has one (keys: where, what)."""
    hull = {r["camera"]: _float(r["hull_max_displacement_px"]) for r in _csv(results, "backward_error_table2.csv")}
    restarts = results / "table2_restarts.json"
    if restarts.exists():
        minima, restarted = restart_outcome(json.loads(restarts.read_text()))
        fits = f"kbref's fits are {'' if minima else 'NOT all '}minima of Eq. (18) on those 491 ({restarted}); "
    else:
        fits = "whether kbref's fits are minima of Eq. (18) was not tested in this run; "
    cosmicar = ("not fully explained: Heikkilä's data file holds 491 circles, the paper's target 512 (docs/section5.md); "
                + fits +
                "p6, p9 and p23 come out above the paper and δ8 below, so the cause is shared by the Kannala–Brandt "
                "fits or lies in the data, which the printed text does not let us check")
    out = {("Table 2", f"RMS residual, Cosmicar, {MODEL_NAME[m]} (px)"): cosmicar for m in TABLE2_MODELS}
    h = hull.get("Cosmicar")
    out[("§5.1", "Cosmicar: backward-model error of p23, maximum displacement (px)")] = (
        "ours is below the paper's over every pixel of the image"
        + (f" and {_fmt(h)} px inside the control points' hull" if h is not None else "")
        + "; the pixel set and the p23 fit behind the paper's figure are not stated: unexplained")
    out[("§5.3", "RMS distance between the projected circles' centroids and the projected centres (px)")] = (
        "the synthetic set-up (camera, circle size, poses) is described only in words; kbref's reconstruction of it "
        "(docs/section5.md) gives the smaller bias: unexplained beyond that")
    return out


#: Fig. 4's claim holds when the corrected lines are straight to this (px of the corrected image):
#: under a line's width in the figure, what "straight" can mean for a picture. NOT IN PAPER.
FIG4_STRAIGHT_PX = 2.0


def paper_claims(results: Path) -> list[dict]:
    """Every result claim of the paper, with the outcome here: holds / does not hold / not testable
    here / not reproduced, and the evidence (from the same results)."""
    claims = []

    def add(where, claim, verdict, evidence):
        claims.append(dict(where=where, claim=claim, verdict=verdict, evidence=evidence))

    t1 = {(r["projection"], r["model"]): _float(r["max_error_px"]) for r in _csv(results, "table1.csv")}
    if t1:
        worst = {m: max(t1[(p, m)] for p in PROJECTIONS) for m in TABLE1_MODELS}
        best2 = min(("M1", "M2", "P3"), key=lambda m: worst[m])
        add("§3, Table 1", "P3 has the best overall performance of the two-parameter models",
            "holds" if best2 == "P3" else "does not hold",
            "worst error over the five projections: " + ", ".join(f"{m} {_fmt(worst[m])} px" for m in ("M1", "M2", "P3")))
        sub = {m: all(t1[(p, m)] < 1.0 for p in PROJECTIONS) for m in TABLE1_MODELS}
        add("§3, Table 1", "sub-pixel accuracy for all five projections requires the five-parameter P9",
            "holds" if sub["P9"] and not any(sub[m] for m in ("M1", "M2", "P3")) else "does not hold",
            f"P9's worst error {_fmt(worst['P9'])} px; each two-parameter model exceeds 1 px on some projection")
    t2 = {(r["camera"], r["model"]): _float(r["rms_px"]) for r in _csv(results, "table2.csv")
          if r["centroid_correction"] == "True" and r["step4"] == "staged"}
    if t2:
        d8, p9, p23, p6 = (t2.get(("Cosmicar", m)) for m in ("delta8", "p9", "p23", "p6"))
        add("§5.1, Table 2", "p9 gives slightly smaller residuals than δ8 (both have eight degrees of freedom)",
            "does not hold (Cosmicar); Sony not testable" if p9 > d8 else "holds (Cosmicar); Sony not testable",
            f"Cosmicar p9 {p9:.4f} px against δ8 {d8:.4f} px (paper 0.055 against 0.061)")
        add("§5.1, Table 2", "the full model p23 gives the smallest residuals",
            "holds (Cosmicar); Sony not testable" if p23 <= min(d8, p6, p9) else "does not hold (Cosmicar)",
            f"Cosmicar p23 {p23:.4f} px, the others {min(d8, p6, p9):.4f} px and above")
    add("§5.1", "on the Sony set the full model describes the camera better (additional image: p23 0.049, p9 0.071 px)",
        "not testable here", NOT_AVAILABLE)
    fig3 = results / "fig3_residuals.json"
    if fig3.exists():
        f3 = json.loads(fig3.read_text())
        add("§5.1, Fig. 3(b)", "the relatively large residuals sit in the lower right corner of the calibration image",
            "holds" if f3["worst_quadrant"] == "lower right" else "does not hold on the data as shipped",
            f"mean residual of Cosmicar p23 by image quadrant: "
            + ", ".join(f"{q} {v:.4f} px" for q, v in f3["quadrant_mean_px"].items())
            + f"; the largest {f3['n_largest']} residuals: {f3['largest_by_quadrant']}")
    back = {r["camera"]: r for r in _csv(results, "backward_error_table2.csv")}
    back_fe = {r["camera"]: r for r in _csv(results, "backward_error.csv")}
    if back:
        worst = max(_float(r["max_displacement_px"]) or 0 for r in back.values())
        add("§5.1–5.2", "the backward-model error of p23 (Eq. 16's first-order inverse) is small enough to ignore",
            "holds" if worst < 0.01 else "does not hold",
            "max displacement over the image: " + ", ".join(
                f"{c} {_fmt(_float(r['max_displacement_px']))} px" for c, r in {**back, **back_fe}.items()
                if _float(r["max_displacement_px"]) is not None))
    t3 = [r for r in _csv(results, "table3.csv") if r["rms_px"] and r["step4"] == "staged"]
    if t3:
        cams = sorted({r["camera"] for r in t3})
        ok = []
        for c in cams:
            v = {r["model"]: float(r["rms_px"]) for r in t3 if r["camera"] == c}
            ok.append((c, v["p23"] <= v["p9"] <= v["p6"], v))
        add("§5.2, Table 3", "p23 has the smallest residual and p9 is almost as good (fish-eye lenses)",
            "holds on kbref's fish-eye stand-ins (Watec, ORIFL not available)" if all(o for _, o, _ in ok)
            else "does not hold on every stand-in",
            "; ".join(f"{c}: p6 {v['p6']:.4f}, p9 {v['p9']:.4f}, p23 {v['p23']:.4f} px" for c, _, v in ok))
    f4 = results / "fig4.json"
    claim4 = "a fish-eye can be calibrated from one view of the plane (p6, 60 points), straight lines then straight"
    if not f4.exists():
        add("§5.2, Fig. 4", claim4, "not measured in this run", "make tables, part realdata, writes results/fig4.json")
    else:
        d = json.loads(f4.read_text())
        add("§5.2, Fig. 4", claim4, f"holds: straight to {d['worst_px']:.2f} px" if d["worst_px"] < FIG4_STRAIGHT_PX
            else f"does not hold: {d['worst_px']:.2f} px off straight",
            f"one rendered view of a plane through JY left's p23 ({d['n_points']} points, 0.1 px noise; the paper's "
            f"image is not available): p6 RMS {d['rms_px']:.3f} px; the image corrected with that p6 has the board's "
            f"lines straight to {d['worst_px']:.2f} px (f = {d['f_pinhole']:.0f} px); results/fig4.json")
    cb = results / "centroid_bias.json"
    if cb.exists():
        d = json.loads(cb.read_text())
        nf = d.get("noise_free_calibration", {})
        w, wo = nf.get("with_correction", {}), nf.get("without_correction", {})
        add("§5.3", "without the centroid correction the estimated parameters would be biased",
            "holds" if wo.get("rms_estimation_px", 0) > w.get("rms_estimation_px", 1) else "does not hold",
            f"noise-free synthetic calibration: RMS estimation error {w.get('rms_estimation_px', float('nan')):.4f} px "
            f"with the correction, {wo.get('rms_estimation_px', float('nan')):.4f} px without; centroid bias "
            f"{d.get('rms_bias_px', float('nan')):.3f} px RMS (paper 0.45)")
    f6 = _csv(results, "fig6.csv")
    if f6:
        noise = sorted({float(r["noise_std"]) for r in f6})
        gaps, est = [], []
        for s in noise:
            rs = [r for r in f6 if float(r["noise_std"]) == s and r["converged"] == "True"]
            m = sum(float(r["rms_measurement_px"]) for r in rs) / len(rs)
            res = sum(float(r["rms_residual_px"]) for r in rs) / len(rs)
            e = sum(float(r["rms_estimation_px"]) for r in rs) / len(rs)
            gaps.append(abs(m ** 2 - res ** 2 - e ** 2) / m ** 2)
            est.append((s, e, m))
        add("§5.3, Fig. 6", "the RMS errors approximately satisfy the Pythagorean equality (measurement² ≈ "
            "residual² + estimation²): the calibration reached the global minimum",
            "holds" if max(gaps) < 0.1 else "does not hold",
            f"largest gap (measurement² − residual² − estimation²) / measurement², in absolute value, over the "
            f"{len(noise)} noise levels (means of the trials): {100 * max(gaps):.2f} %")
        s, e, m = est[-1]
        add("§5.3, Fig. 6", "the RMS estimation error stays low even at large noise",
            "holds" if e < 0.5 * m else "does not hold",
            f"at the largest image noise, σ = {s:g} gray levels: estimation {e:.3f} px against measurement {m:.3f} px")
    return claims


def markdown(results: Path) -> str:
    """The two tables, for the top of REPORT.md."""
    rows = paper_numbers(results)
    n_have = sum(r["ours"] is not None for r in rows)
    n_agree = sum(bool(r["agree"]) for r in rows)
    out = ["## The reproduction at a glance", "",
           f"### Every number the paper prints ({len(rows)}): {n_have} measured here, {n_agree} of them agree by the "
           "paper's own rounding", "",
           "`agree`: ours rounded to the decimals (or significant digits) the paper prints equals the paper's number. "
           "Generated from the results below (`compare/paper/numbers.py`).", "",
           "| where | what | paper | kbref | agree | why not |", "|---|---|---|---|---|---|"]
    for r in rows:
        a = {True: "yes", False: "no", None: "—"}[r["agree"]]
        out.append(f"| {r['where']} | {r['what']} | {r['paper']} | {_fmt(r['ours'])} | {a} | {r['note']} |")
    claims = paper_claims(results)
    out += ["", f"### Every result claim of the paper ({len(claims)})", "",
            "| where | claim | here | evidence |", "|---|---|---|---|"]
    for c in claims:
        out.append("| " + " | ".join(str(c[k]).replace("|", "/") for k in ("where", "claim", "verdict", "evidence")) + " |")
    return "\n".join(out) + "\n"
