"""Printable targets: the SVG/PDF sizes are exact (parsed back with xml.etree and a MediaBox
regex), each square sits where the board says, the ChArUco drawing (rasterised here from the
SVG's own rects) equals cv2.aruco's generateImage and is detected by jaxcal's detector with
every corner and cv2's ids, also after re-imaging through a simulated camera; bad input."""

import json
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from jaxcal.cli import main
from jaxcal.design.target import PT_PER_MM, make_target, to_svg, write_target

cv2 = pytest.importorskip("cv2")
SVG = "{http://www.w3.org/2000/svg}"


def _mm(text: str) -> float:
    assert text.endswith("mm"), text
    return float(text[:-2])


def _board_shapes(root):
    g = next(e for e in root.iter(f"{SVG}g") if e.get("id") == "board")
    rects = [tuple(float(r.get(k)) for k in ("x", "y", "width", "height")) for r in g.iter(f"{SVG}rect")]
    circles = [tuple(float(c.get(k)) for k in ("cx", "cy", "r")) for c in g.iter(f"{SVG}circle")]
    return rects, circles


def _rasterise(root, px_per_mm: float) -> np.ndarray:
    """The SVG's board rects and circles drawn into a white uint8 image (area sampling: each
    pixel is drawn at 4x and averaged, so edges are exact to a quarter pixel)."""
    W, H = _mm(root.get("width")), _mm(root.get("height"))
    s = 4 * px_per_mm
    img = np.full((int(round(H * s)), int(round(W * s))), 255, np.uint8)
    rects, circles = _board_shapes(root)
    for x, y, w, h in rects:
        img[int(round(y * s)) : int(round((y + h) * s)), int(round(x * s)) : int(round((x + w) * s))] = 0
    for cx, cy, r in circles:
        cv2.circle(img, (int(round(cx * s * 16)), int(round(cy * s * 16))), int(round(r * s * 16)), 0,
                   -1, lineType=cv2.LINE_8, shift=4)
    return cv2.resize(img, (img.shape[1] // 4, img.shape[0] // 4), interpolation=cv2.INTER_AREA)


def test_contract_svg_root_size_is_board_plus_margins_and_squares_are_exact(tmp_path):
    out = tmp_path / "board.svg"
    assert main(["target", "--pattern", "chessboard", "--squares", "10x7", "--square", "25",
                 "--out", str(out)]) == 0
    root = ET.parse(out).getroot()
    # default margin 20 mm: 250 + 40 by 175 + 40
    assert abs(_mm(root.get("width")) - 290.0) < 0.01 and abs(_mm(root.get("height")) - 215.0) < 0.01
    assert [float(v) for v in root.get("viewBox").split()] == [0, 0, 290, 215]
    rects, _ = _board_shapes(root)
    expect = {(20 + 25 * c, 20 + 25 * r) for r in range(7) for c in range(10) if (r + c) % 2 == 0}
    assert len(rects) == 35 and {(x, y) for x, y, _, _ in rects} == expect
    assert all(abs(w - 25) < 1e-9 and abs(h - 25) < 1e-9 for _, _, w, h in rects)
    side = json.loads((tmp_path / "board.json").read_text())
    assert side["calibrate_args"] == ["--pattern", "chessboard", "--inner-corners", "9x6",
                                      "--square", "0.025"]
    assert "jaxcal calibrate IMAGES --pattern chessboard --inner-corners 9x6" in out.read_text()
    # the scale bar: a 100 mm line (the longest of 100, 50, 20, 10, 5 within the board width)
    g = next(e for e in root.iter(f"{SVG}g") if e.get("id") == "annotations")
    lens = [abs(float(e.get("x2")) - float(e.get("x1"))) for e in g.iter(f"{SVG}line")]
    assert max(lens) == pytest.approx(100.0, abs=1e-9)


def test_pdf_mediabox_is_the_sheet_to_a_hundredth_of_a_millimetre(tmp_path):
    sheet = make_target("charuco", (5, 7), 30.0, marker_mm=22.0, margin_mm=12.5)
    path, _ = write_target(sheet, tmp_path / "b.pdf")
    data = path.read_bytes()
    assert data.startswith(b"%PDF-1.4") and data.rstrip().endswith(b"%%EOF")
    box = [float(v) for v in re.search(rb"/MediaBox \[([^\]]+)\]", data).group(1).split()]
    assert abs(box[2] / PT_PER_MM - (150 + 25)) < 0.01 and abs(box[3] / PT_PER_MM - (210 + 25)) < 0.01
    # every filled rectangle of the content stream (mm frame) is one of the SVG's rects
    rects = {tuple(round(float(v), 6) for v in m.groups()) for m in
             re.finditer(rb"([-\d.]+) ([-\d.]+) ([-\d.]+) ([-\d.]+) re f", data)}
    svg_rects, _ = _board_shapes(ET.fromstring(to_svg(sheet)))
    assert rects == {tuple(round(v, 6) for v in r) for r in svg_rects} and len(rects) > 100
    assert f"{PT_PER_MM:.10f} 0 0 {-PT_PER_MM:.10f} 0".encode() in data
    # the xref offsets point at the objects (a reader can open it)
    xref = int(re.search(rb"startxref\n(\d+)", data).group(1))
    offs = [int(m) for m in re.findall(rb"(\d{10}) 00000 n", data[xref:])]
    assert all(data[o:].startswith(b"%d 0 obj" % (i + 1)) for i, o in enumerate(offs))


def test_charuco_drawing_matches_cv2_and_is_detected_with_every_corner_and_id(tmp_path):
    from jaxcal.calib import detect_board

    sheet = make_target("charuco", (5, 7), 20.0, marker_mm=16.0, margin_mm=10.0)  # 2 mm modules
    path, side = write_target(sheet, tmp_path / "c.svg")
    root = ET.parse(path).getroot()
    img = _rasterise(root, 10.0)  # 10 px/mm
    # cv2's own drawing of the same board, 200 px per square, 100 px margin
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)
    cb = cv2.aruco.CharucoBoard((5, 7), 0.020, 0.016, d)
    ref = cb.generateImage((1000 + 200, 1400 + 200), marginSize=100)
    core = (slice(100, 1500), slice(100, 1100))
    assert img.shape == ref.shape
    assert np.mean(np.abs(img[core].astype(int) - ref[core].astype(int)) > 128) < 1e-4
    board = json.loads(side.read_text())["board"]
    from jaxcal.design.target import board_from_sidecar

    b = board_from_sidecar(side)
    assert (b.cols, b.rows, b.square_m, b.marker_m) == (board["cols"], board["rows"], 0.02, 0.016)
    small = cv2.resize(img, (img.shape[1] // 4, img.shape[0] // 4), interpolation=cv2.INTER_AREA)
    det = detect_board(small, b)
    assert det.found and sorted(det.point_ids) == list(range(24))
    # positions: board corner id -> sheet mm -> px (2.5 px/mm, pixel centres at integers)
    truth = (b.object_points()[det.point_ids, :2] * 1000 + np.array(sheet.board_origin_mm)) * 2.5 - 0.5
    assert np.max(np.linalg.norm(det.pixels - truth, axis=1)) < 0.3
    # ids: cv2's marker detection on the same raster finds cv2's board ids
    corners, ids, _ = cv2.aruco.ArucoDetector(d).detectMarkers(small)
    assert sorted(np.asarray(ids).ravel().tolist()) == sorted(np.asarray(cb.getIds()).ravel().tolist())


def test_charuco_reimaged_by_a_simulated_camera_is_detected_at_the_projected_corners():
    """The sheet seen by a pinhole camera (f 900 px) 0.45 m away, tilted 25 degrees: the
    detected corners lie at the projections of the board's object points."""
    from jaxcal.calib import detect_board

    sheet = make_target("charuco", (5, 7), 25.0, marker_mm=18.0, margin_mm=10.0)
    import xml.etree.ElementTree as ET2

    from jaxcal.design.target import to_svg

    root = ET2.fromstring(to_svg(sheet))
    s = 3.0  # px/mm of the flat raster (near the image scale: warpPerspective does not area-average)
    flat = _rasterise(root, s)
    K = np.array([[900.0, 0, 639.5], [0, 900.0, 479.5], [0, 0, 1]])
    a = np.radians(25)
    R = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    c = np.array(sheet.board_origin_mm) / 1000 + np.array(sheet.board_size_mm) / 2000
    t = np.array([0, 0, 0.45]) - R @ np.array([c[0], c[1], 0])
    # flat pixel (u, v) -> sheet metres ((u + 0.5) / s / 1000) -> camera
    S = np.array([[1 / (s * 1000), 0, 0.5 / (s * 1000)], [0, 1 / (s * 1000), 0.5 / (s * 1000)], [0, 0, 1]])
    Hm = K @ np.column_stack([R[:, 0], R[:, 1], t]) @ S
    img = cv2.warpPerspective(flat, Hm, (1280, 960), flags=cv2.INTER_AREA, borderValue=255)
    b = sheet.board
    det = detect_board(img, b)
    assert det.found and det.num_points == 24
    obj = b.object_points()[det.point_ids] + np.array([*sheet.board_origin_mm, 0]) / 1000
    pc = obj @ R.T + t
    uv = pc[:, :2] / pc[:, 2:] * 900 + np.array([639.5, 479.5])
    assert np.max(np.linalg.norm(det.pixels - uv, axis=1)) < 0.5


@pytest.mark.parametrize("pattern,squares", [("circles", (4, 5)), ("acircles", (4, 11))])
def test_circle_grids_are_found_in_order_at_their_centres(pattern, squares):
    from jaxcal.calib import detect_board
    from jaxcal.design.target import to_svg

    sheet = make_target(pattern, squares, 15.0, margin_mm=10.0)
    root = ET.fromstring(to_svg(sheet))
    _, circles = _board_shapes(root)
    centres = np.array([(x, y) for x, y, _ in circles])
    obj = sheet.board.object_points()[:, :2] * 1000 + np.array(sheet.board_origin_mm)
    assert np.allclose(centres, obj, atol=1e-9)
    img = _rasterise(root, 4.0)
    det = detect_board(img, sheet.board)
    assert det.found and det.num_points == squares[0] * squares[1]
    truth = obj * 4.0 - 0.5
    err = np.linalg.norm(det.pixels - truth, axis=1)
    if err.max() > 5:  # a symmetric grid may be read from the opposite corner
        err = np.linalg.norm(det.pixels[::-1] - truth, axis=1)
    assert err.max() < 0.3


@pytest.mark.parametrize("argv,needle", [
    (["--squares", "30x20", "--square", "25", "--page", "A4"], "larger than the page A4"),
    (["--pattern", "charuco", "--squares", "5x7", "--square", "20", "--marker", "20"],
     "marker 20 mm >= square 20 mm"),
    (["--pattern", "charuco", "--squares", "5x7", "--square", "20", "--marker", "15",
      "--dictionary", "DICT_9X9_7"], "DICT_6X6_250"),
    (["--squares", "10x7", "--square", "25", "--page", "B7"], "--page must be one of A4"),
    (["--squares", "10x7", "--square", "-1"], "--square must be a positive length"),
    (["--squares", "10", "--square", "25"], "--squares must look like COLSxROWS"),
])
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, argv, needle):
    out = tmp_path / "b.svg"
    assert main(["target", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not out.exists() and not (tmp_path / "b.json").exists()


def test_page_error_states_both_sizes():
    with pytest.raises(ValueError, match=r"790 x 540 mm.*A4 \(210 x 297 mm\)"):
        make_target("chessboard", (30, 20), 25.0, page="A4")


def test_existing_output_needs_overwrite(tmp_path, capsys):
    out = tmp_path / "b.svg"
    args = ["target", "--squares", "4x3", "--square", "20", "--out", str(out)]
    assert main(args) == 0
    assert main(args) == 2 and "--overwrite" in capsys.readouterr().err
    assert main([*args, "--overwrite"]) == 0


def _render_view(flat, s, origin_mm, K, dist, R, t, size):
    """The flat sheet raster (s px/mm) seen by an OPENCV camera (K, dist) at cam_from_sheet
    (R, t; sheet metres, z = 0): each output pixel is undistorted (cv2.undistortPoints), its
    ray cut with the sheet plane and the raster sampled there (cv2.remap)."""
    w, h = size
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], -1).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(pts, K, dist).reshape(-1, 2)
    rays = np.concatenate([xy, np.ones((len(xy), 1))], 1)
    # plane z_sheet = 0: n . (lambda ray - t) = 0 with n = R[:, 2]
    n = R[:, 2]
    lam = (n @ t) / (rays @ n)
    X = (lam[:, None] * rays - t) @ R  # sheet coordinates (m)
    mx = (X[:, 0] * 1000 * s - 0.5).reshape(h, w).astype(np.float32)
    my = (X[:, 1] * 1000 * s - 0.5).reshape(h, w).astype(np.float32)
    return cv2.remap(flat, mx, my, cv2.INTER_LINEAR, borderValue=255)


@pytest.mark.slow
def test_charuco_sheet_reimaged_with_distortion_is_calibrated_by_jaxcal_calibrate(tmp_path):
    """Render the ChArUco sheet into the plan-calibration default poses of an OPENCV camera
    with distortion, then `jaxcal calibrate` with the sidecar's own options: the focal and
    distortion come back close to the rendering camera's."""
    from jaxcal.design import calibration_plan as cp
    from jaxcal.design.target import to_svg

    sheet = make_target("charuco", (5, 7), 25.0, marker_mm=18.0, margin_mm=10.0)
    root = ET.fromstring(to_svg(sheet))
    s = 6.0
    flat = _rasterise(root, s)
    W, H = 800, 600
    truth = np.array([700.0, 700.0, 399.5, 299.5, -0.12, 0.05, 0.0, 0.0])
    K = np.array([[truth[0], 0, truth[2]], [0, truth[1], truth[3]], [0, 0, 1]])
    dist = np.array([truth[4], truth[5], 0, 0, 0])
    plan = cp.make_plan("OPENCV", truth, W, H, sheet.board, cp.default_poses(W, H, (0.3, 0.45)))
    origin = np.array([*sheet.board_origin_mm, 0.0]) / 1000
    paths = []
    for i, (R, t) in enumerate(zip(plan.rotation, plan.translation)):
        # plan poses are cam_from_board; the sheet frame is the board's shifted by -origin
        img = _render_view(flat, s, sheet.board_origin_mm, K, dist, R, t - R @ origin, (W, H))
        p = tmp_path / f"v{i:02d}.png"
        cv2.imwrite(str(p), img)
        paths.append(str(p))
    _, side_path = write_target(sheet, tmp_path / "board.svg")
    args = json.loads(side_path.read_text())["calibrate_args"]
    out = tmp_path / "cal"
    assert main(["calibrate", *paths, *args, "--out", str(out), "--no-images"]) == 0
    cal = json.loads((out / "calibration.json").read_text())
    names = ("fx", "fy", "cx", "cy", "k1", "k2")
    got = np.array([cal["params"][n] for n in names])
    sig = np.array([cal["sigma"][n] for n in names])
    # every rendered view detected and used; the rendering camera within 4 posterior sigma
    assert sum(1 for r in cal["per_image"] if r.get("used")) == len(paths)
    assert np.all(np.abs(got - truth[:6]) < 4 * sig), (got, sig)
    assert abs(got[0] / truth[0] - 1) < 0.01
