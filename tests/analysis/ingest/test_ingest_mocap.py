"""Motion-capture exports: synthetic QTM TSV files (QTM's documented layout) and pose text."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from analysis.ingest import IngestError, detect_kind, load_flight, read_qtm_tsv

FREQ = 100
N = 300


def swing(t: np.ndarray) -> dict[str, np.ndarray]:
    quad = np.column_stack([0.4 * t, np.sin(t), 1.2 + 0.1 * t])
    l = 0.6 + 0.05 * t
    th_x = 0.15 * np.sin(2 * math.pi * 0.8 * t)
    th_y = -0.1 * np.sin(2 * math.pi * 0.8 * t + 0.5)
    u = np.column_stack([np.sin(th_x) * np.cos(th_y), np.sin(th_y), -np.cos(th_x) * np.cos(th_y)])
    # the quadrotor rolls, pitches and yaws a little (Qualisys standard angles, degrees)
    rpy = np.column_stack([5 * np.sin(t), -3 * np.cos(t), 30 + 10 * t])
    return {
        "quad": quad,
        "payload": quad + l[:, None] * u,
        "l": l,
        "th_x": th_x,
        "th_y": th_y,
        "rpy": rpy,
    }


def _body_fields(p_m: np.ndarray, rpy_deg: np.ndarray, residual: float) -> list[str]:
    R = Rotation.from_euler("XYZ", np.radians(rpy_deg)).as_matrix()
    rot = R.T.reshape(9)  # column by column
    values = [*(p_m * 1000.0), *rpy_deg, residual, *rot]
    return [f"{v:.6f}" for v in values]


SIX_D_FIELDS = ["X", "Y", "Z", "Roll", "Pitch", "Yaw", "Residual"] + [f"Rot[{i}]" for i in range(9)]


def write_6d(path: Path, new_layout: bool = True, missing_frame: int = 120) -> Path:
    t = np.arange(N) / FREQ
    g = swing(t)
    lines = [
        "FILE_VERSION\t2.0.0" if new_layout else "NO_OF_FRAMES\t" + str(N),
        f"NO_OF_FRAMES\t{N}" if new_layout else "NO_OF_CAMERAS\t8",
        "NO_OF_CAMERAS\t8",
        "NO_OF_BODIES\t2",
        f"FREQUENCY\t{FREQ}",
        "NO_OF_ANALOG\t0",
        "ANALOG_FREQUENCY\t0",
        "DESCRIPTION\t--",
        "TIME_STAMP\t2024-05-02, 10:11:12.345\t1234.56789",
        "DATA_INCLUDED\t6D",
        "EVENT\trelease\t151\t1.500",
        "BODY_NAMES\tquad\tpayload",
    ]
    if new_layout:
        lines += ["TRANSLATION_ORIGIN\tGlobal\tGlobal", "ROTATION_ORIGIN\tGlobal\tGlobal"]
        header = ["Frame", "Time"]
        for name in ("quad", "payload"):
            header += [f"{name} {f}" for f in SIX_D_FIELDS]
        lines.append("\t".join(header))
    else:
        lines.append("\t".join(f" {f}" for f in SIX_D_FIELDS))
    for i in range(N):
        row = [str(i + 1), f"{t[i]:.5f}"] if new_layout else []
        row += _body_fields(g["quad"][i], g["rpy"][i], 1.2)
        if i == missing_frame:
            row += ["0.000000"] * 6 + ["-1.000000"] + ["0.000000"] * 9
        else:
            row += _body_fields(g["payload"][i], np.zeros(3), 0.9)
        lines.append("\t".join(row))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def write_3d(path: Path) -> Path:
    """Old-style 3D export: MARKER_NAMES, no column header, no frame/time columns."""
    t = np.arange(N) / FREQ
    g = swing(t)
    lines = [
        f"NO_OF_FRAMES\t{N}",
        "NO_OF_CAMERAS\t8",
        "NO_OF_MARKERS\t2",
        f"FREQUENCY\t{FREQ}",
        "NO_OF_ANALOG\t0",
        "ANALOG_FREQUENCY\t0",
        "DESCRIPTION\t--",
        "TIME_STAMP\t2024-05-02, 10:11:12",
        "DATA_INCLUDED\t3D",
        "MARKER_NAMES\tdrone\tload",
    ]
    for i in range(N):
        payload = np.zeros(3) if i == 50 else g["payload"][i] * 1000.0  # 0 0 0: marker lost
        values = [*(g["quad"][i] * 1000.0), *payload]
        lines.append("\t".join(f"{v:.4f}" for v in values))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize("new_layout", [True, False])
def test_qtm_6d_export(tmp_path: Path, new_layout: bool) -> None:
    path = write_6d(tmp_path / "flight_6d.tsv", new_layout)
    assert detect_kind(path) == "qtm-tsv"
    flight = load_flight(path)
    f = flight.frame
    assert flight.kind == "qtm-tsv" and f.height == N
    t = f["t"].to_numpy()
    np.testing.assert_allclose(t, np.arange(N) / FREQ, atol=1e-9)
    g = swing(t)
    np.testing.assert_allclose(f.select("x", "y", "z").to_numpy(), g["quad"], atol=1e-6)  # mm->m
    ok = np.arange(N) != 120
    for name, truth in (("l", g["l"]), ("theta_x", g["th_x"]), ("theta_y", g["th_y"])):
        np.testing.assert_allclose(f[name].to_numpy()[ok], truth[ok], atol=2e-5)
    assert np.isnan(f["l"][120]) and np.isnan(f["x_p"][120])  # residual -1: body not seen
    q = f.select("qw", "qx", "qy", "qz").to_numpy()
    truth_q = Rotation.from_euler("XYZ", np.radians(g["rpy"])).as_quat(scalar_first=True)
    truth_q *= np.sign(truth_q[:, :1])
    np.testing.assert_allclose(q, truth_q, atol=1e-6)
    inner = (t > 0.1) & (t < 2.9) & (np.abs(t - 1.2) > 0.1)
    th_x_dot = 0.15 * 2 * math.pi * 0.8 * np.cos(2 * math.pi * 0.8 * t)
    np.testing.assert_allclose(f["theta_x_dot"].to_numpy()[inner], th_x_dot[inner], atol=5e-3)
    np.testing.assert_allclose(f["x_dot"].to_numpy()[inner], 0.4, atol=1e-3)
    assert [(e.kind, e.detail, e.t) for e in flight.events] == [
        ("mocap_event", "release", pytest.approx(1.5))
    ]
    assert any("Rot[0..8]" in n for n in flight.notes)


def test_qtm_euler_only_gives_the_same_attitude(tmp_path: Path) -> None:
    path = write_6d(tmp_path / "full.tsv")
    lines = path.read_text().splitlines()
    keep = 2 + 7  # Frame, Time, then X..Residual of the quadrotor
    trimmed = []
    for line in lines:
        cells = line.split("\t")
        if len(cells) > 20:  # the column header and the data rows: drop the quad's Rot[]
            cells = cells[:keep] + cells[keep + 9 :]
        trimmed.append("\t".join(cells))
    euler_only = tmp_path / "euler.tsv"
    euler_only.write_text("\n".join(trimmed) + "\n")
    a = load_flight(path).frame.select("qw", "qx", "qy", "qz").to_numpy()
    b = load_flight(euler_only).frame.select("qw", "qx", "qy", "qz").to_numpy()
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_qtm_3d_markers(tmp_path: Path) -> None:
    path = write_3d(tmp_path / "markers.tsv")
    raw = read_qtm_tsv(path)
    assert raw.info["data_included"] == "3D" and set(raw.tables) == {"drone", "load"}
    flight = load_flight(path)  # "drone" and "load" are recognised names
    f = flight.frame
    g = swing(f["t"].to_numpy())
    ok = np.arange(N) != 50
    np.testing.assert_allclose(f["l"].to_numpy()[ok], g["l"][ok], atol=1e-6)
    assert np.isnan(f["l"][50])
    assert "qw" not in f.columns  # markers carry no attitude: absent, not zeros


def test_qtm_bodies_need_a_profile_when_names_are_unknown(tmp_path: Path) -> None:
    path = write_6d(tmp_path / "flight.tsv")
    text = path.read_text().replace("quad", "rb1").replace("payload", "rb2")
    renamed = tmp_path / "renamed.tsv"
    renamed.write_text(text)
    with pytest.raises(
        IngestError, match=r"cannot tell which body is the quadrotor among rb1, rb2"
    ):
        load_flight(renamed)
    profile = tmp_path / "bodies.toml"
    profile.write_text('[bodies]\nquadrotor_pose = "rb1"\npayload = "rb2"\n')
    assert "l" in load_flight(renamed, profile).frame.columns
    profile.write_text('[bodies]\nquadrotor_pose = "rb9"\n')
    with pytest.raises(IngestError, match=r"'rb9' is not in this export; bodies/markers: rb1, rb2"):
        load_flight(renamed, profile)


def test_pose_text_without_header_is_read_in_tum_order(tmp_path: Path) -> None:
    t = 1000.0 + np.arange(50) / 20.0
    rows = [
        f"{ti:.3f} {ti - 1000:.3f} 2.0 3.0 0 0 {math.sin(0.2):.9f} {math.cos(0.2):.9f}" for ti in t
    ]
    path = tmp_path / "traj.txt"
    path.write_text("\n".join(rows) + "\n")
    assert detect_kind(path) == "pose-txt"
    f = load_flight(path).frame
    assert f["t"][0] == 0.0 and f["t"][-1] == pytest.approx(2.45)
    np.testing.assert_allclose(f["x"], t - 1000.0, atol=1e-9)
    np.testing.assert_allclose(f["qw"], math.cos(0.2), atol=1e-9)
    np.testing.assert_allclose(f["x_dot"], 1.0, atol=1e-6)


def test_pose_csv_with_euroc_header_in_nanoseconds(tmp_path: Path) -> None:
    header = (
        "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],"
        "q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []"
    )
    start = 1_403_715_524_912_143_000
    rows = [f"{start + i * 5_000_000},{0.01 * i},1.0,1.5,0.5,0.5,0.5,0.5" for i in range(100)]
    path = tmp_path / "data.csv"
    path.write_text("\n".join([header, *rows]) + "\n")
    f = load_flight(path).frame
    assert f["t"][-1] == pytest.approx(0.495)
    np.testing.assert_allclose(f.select("qw", "qx", "qy", "qz").to_numpy()[0], [0.5] * 4)
    np.testing.assert_allclose(f["x_dot"], 2.0, atol=1e-6)
