"""Worked example for docs/validate-your-implementation.md: OpenCV's fisheye model playing
"your implementation", checked with `kbref check`.

    python docs/examples/opencv_as_implementation.py fixtures/conformance/fisheye180_p9.json OUTDIR

writes OUTDIR/pixels.csv (u,v for every entry of "points") and OUTDIR/backward.csv
(theta,phi for every entry of "query_pixels"). Rows OpenCV cannot represent are written as
`unsupported`; with a third argument `--naive` every row goes through OpenCV as it is. Only the conformance file and OpenCV are used: this is what an engineer with
their own code would write.
"""
import json
import sys
from pathlib import Path

import cv2
import numpy as np

case = json.loads(Path(sys.argv[1]).read_text())
out = Path(sys.argv[2])
out.mkdir(parents=True, exist_ok=True)
p = case["params"]
if any(abs(p.get(n, 0.0)) > 0 for n in ("i1", "i2", "i3", "i4", "j1", "j2", "j3", "j4")):
    sys.exit(f"{sys.argv[1]}: this case has asymmetric terms; OpenCV's fisheye model has none (use a p6/p9 case)")

# the paper's r(θ) = k1θ + k2θ³ + … and OpenCV's θd = θ(1 + d1θ² + …) scaled by fx:
# fx = mu·k1, fy = mv·k1, d_n = k_{n+1}/k1 (pixel origin: both at the centre of the top-left pixel)
k = [p["k1"], p["k2"], p["k3"], p["k4"], p["k5"]]
K = np.array([[p["mu"] * k[0], 0.0, p["u0"]], [0.0, p["mv"] * k[0], p["v0"]], [0.0, 0.0, 1.0]])
D = np.array(k[1:]) / k[0]

# forward: OpenCV computes θ = atan(r) from x = X/Z, so rays with Z <= 0 cannot be represented
X = np.array(case["points"], float)
naive = sys.argv[3:] == ["--naive"]
front = (X[:, 2] > 0) | naive
uv = np.full((len(X), 2), np.nan)
proj, _ = cv2.fisheye.projectPoints(X[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
uv[front] = proj.reshape(-1, 2)
rows = ["unsupported,unsupported" if np.isnan(a) else f"{a:.17g},{b:.17g}" for a, b in uv]
(out / "pixels.csv").write_text("u,v\n" + "\n".join(rows) + "\n")

# backward: cv2.fisheye.undistortPoints returns x = X/Z; pixels at or beyond θ = 90° have no
# such x. A pixel is at θ < 90° when its distorted radius is below θd(90°).
q = np.array(case["query_pixels"], float)
xd = np.column_stack([(q[:, 0] - K[0, 2]) / K[0, 0], (q[:, 1] - K[1, 2]) / K[1, 1]])
t90 = np.pi / 2
thd90 = t90 * (1 + D[0] * t90 ** 2 + D[1] * t90 ** 4 + D[2] * t90 ** 6 + D[3] * t90 ** 8)
ok = (np.hypot(xd[:, 0], xd[:, 1]) < thd90) | naive
xy = cv2.fisheye.undistortPoints(q[ok].reshape(-1, 1, 2), K, D).reshape(-1, 2)
tp = np.full((len(q), 2), np.nan)
tp[ok] = np.column_stack([np.arctan(np.hypot(xy[:, 0], xy[:, 1])), np.arctan2(xy[:, 1], xy[:, 0])])
rows = ["unsupported,unsupported" if np.isnan(a) else f"{a:.17g},{b:.17g}" for a, b in tp]
(out / "backward.csv").write_text("theta,phi\n" + "\n".join(rows) + "\n")
print(f"{out}: {front.sum()} of {len(X)} points projected, {ok.sum()} of {len(q)} pixels undistorted")
