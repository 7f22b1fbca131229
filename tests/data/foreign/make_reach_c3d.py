#!/usr/bin/env python3
"""Writes tests/data/foreign/c3d/reach_yforward.c3d (float-format points) and
reach_yforward_int.c3d (integer-format points, POINT:SCALE 0.1 mm) with the `c3d` package from
PyPI (pure Python, not moirl's writer), and beside each a JSON file with what it holds: the
times, the joint angles the arm was moved through, and every marker's laboratory coordinates
as the same package reads them back from the file (so the integer file's 0.1 mm steps are in).
It also writes gap_yforward.c3d: the float file with the elbow marker not reconstructed
(residual -1, the C3D convention) in frames 61-63 (1-based), which a loader must report.

The recording: a planar reach of a 2-link arm with a hand, minimum jerk in the joint angles
from q = (0.15, 0.50) rad to (1.00, 1.30) rad between 0.25 s and 1.05 s, 130 frames at 100 Hz.
Upper arm 0.31 m, forearm 0.27 m, hand (wrist to fingertip, along the forearm) 0.19 m.
q1 is the shoulder's flexion (0 with the upper arm hanging down, positive forwards), q2 the
elbow's flexion relative to the upper arm.

The laboratory: Y forward, Z up, X to the subject's left (world y = z x y = -X), millimetres,
the shoulder at X = 180 mm, Y = 50 mm, Z = 1350 mm. Labels carry a
subject prefix (`Pat02:RSHO`), and an extra marker (`Pat02:C7`) comes first.

Run: python3 -m venv /tmp/venv && /tmp/venv/bin/pip install c3d==0.6.0 numpy
     /tmp/venv/bin/python tests/data/foreign/make_reach_c3d.py
"""
import json
import math
import os
import warnings

import c3d
import numpy as np

RATE = 100.0
FRAMES = 130
Q_START, Q_END = (0.15, 0.50), (1.00, 1.30)
T_ON, T_OFF = 0.25, 1.05
UPPER_ARM, FOREARM, HAND = 0.31, 0.27, 0.19
SHOULDER_LAB_MM = (180.0, 50.0, 1350.0)
PREFIX = "Pat02:"


def joint_angles(t):
    tau = min(max((t - T_ON) / (T_OFF - T_ON), 0.0), 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    return [a + (b - a) * s for a, b in zip(Q_START, Q_END)]


def world_markers(q):
    """Shoulder, elbow, wrist, finger in world coordinates (m) relative to the shoulder:
    x forward, y lateral, z up."""
    q1, q12 = q[0], q[0] + q[1]
    s = (0.0, 0.0, 0.0)
    e = (UPPER_ARM * math.sin(q1), 0.0, -UPPER_ARM * math.cos(q1))
    w = (e[0] + FOREARM * math.sin(q12), 0.0, e[2] - FOREARM * math.cos(q12))
    f = (w[0] + HAND * math.sin(q12), 0.0, w[2] - HAND * math.cos(q12))
    return [s, e, w, f]


def to_lab_mm(p):
    """World (x forward, y lateral, z up; m, relative to the shoulder) to the laboratory
    (X = -world y, Y = world x, Z = world z; mm, absolute)."""
    return (
        SHOULDER_LAB_MM[0] - 1000.0 * p[1],
        SHOULDER_LAB_MM[1] + 1000.0 * p[0],
        SHOULDER_LAB_MM[2] + 1000.0 * p[2],
    )


def main():
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "c3d")
    write(os.path.join(here, "reach_yforward"), point_scale=-1.0)
    write(os.path.join(here, "reach_yforward_int"), point_scale=0.1)
    write(os.path.join(here, "gap_yforward"), point_scale=-1.0, gap=("RELB", range(60, 63)))


def write(stem, point_scale, gap=None):
    labels = [PREFIX + n for n in ("C7", "RSHO", "RELB", "RWRI", "RFIN")]
    writer = c3d.Writer(point_rate=RATE, point_units="mm  ", point_scale=point_scale)
    expected = {"generator": "c3d %s (PyPI), make_reach_c3d.py" % c3d_version(),
                "point_scale": point_scale, "rate_hz": RATE, "frames": FRAMES, "time_s": [], "q_rad": [],
                "markers_lab_mm": {l: [] for l in labels},
                "upper_arm_m": UPPER_ARM, "forearm_m": FOREARM, "hand_m": HAND,
                "onset_s": T_ON, "offset_s": T_OFF}
    frames = []
    for i in range(FRAMES):
        t = i / RATE
        q = joint_angles(t)
        lab = [to_lab_mm(p) for p in world_markers(q)]
        c7 = (lab[0][0] + 150.0, lab[0][1] - 60.0, lab[0][2] + 80.0)
        pts = np.zeros((len(labels), 5), dtype=np.float32)
        for k, p in enumerate([c7] + lab):
            pts[k, :3] = p
        if gap is not None and i in gap[1]:
            pts[labels.index(PREFIX + gap[0]), 3] = -1.0
        frames.append((pts, np.zeros((0, 0), dtype=np.float32)))
        expected["time_s"].append(t)
        expected["q_rad"].append(q)
    final = world_markers(Q_END)[3]
    expected["final_finger_forward_m"] = final[0]
    writer.add_frames(frames)
    writer.set_point_labels(labels)
    with open(stem + ".c3d", "wb") as h:
        writer.write(h)
    if gap is not None:
        return
    # what the file holds, as the package reads it (lengths in mm, scale applied)
    with open(stem + ".c3d", "rb") as h:
        reader = c3d.Reader(h)
        assert [l.strip() for l in reader.point_labels] == labels
        for _, points, _ in reader.read_frames():
            assert (points[:, 3] >= 0).all()
            for k, label in enumerate(labels):
                expected["markers_lab_mm"][label].append([float(x) for x in points[k, :3]])
    with open(stem + ".json", "w") as h:
        json.dump(expected, h, indent=None, separators=(",", ":"))
        h.write("\n")


def c3d_version():
    try:
        from importlib.metadata import version
        return version("c3d")
    except Exception:
        return "unknown"


if __name__ == "__main__":
    warnings.filterwarnings("ignore", message="No analog data found in file.")
    main()
