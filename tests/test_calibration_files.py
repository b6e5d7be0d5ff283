"""Calibration files (vsrl.vision.calibration_files): ROS camera_info YAML, OpenCV FileStorage
YAML / XML / JSON and ViSP XML read into the same camera; every malformed file refused with a
message naming the file and the problem; through ``vsrl.run``, exit 2; the run folder's
config.toml names the file absolutely and lists no lens beside it."""

import json
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from vsrl import run as runner
from vsrl.vision.calibration_files import CalibrationFileError, parse_calibration, read_calibration
from vsrl.vision.camera import Intrinsics

REPO = Path(__file__).resolve().parents[1]
K = [[590.0, 0.0, 322.0], [0.0, 585.0, 241.0], [0.0, 0.0, 1.0]]
D = [-0.1, 0.02, 0.001, -0.0005, 0.0]

ROS = """image_width: 640
image_height: 480
camera_name: wrist_camera
camera_matrix:
  rows: 3
  cols: 3
  data: [590.0, 0.0, 322.0, 0.0, 585.0, 241.0, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.1, 0.02, 1e-03, -5.0e-04, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [590.0, 0.0, 322.0, 0.0, 0.0, 585.0, 241.0, 0.0, 0.0, 0.0, 1.0, 0.0]
"""

# vpXmlParserCamera's layout; kud is OpenCV's k1, kdu ViSP's own inverse (not used).
VISP = """<?xml version="1.0"?>
<root>
  <camera>
    <name>Camera</name>
    <image_width>640</image_width>
    <image_height>480</image_height>
    <model>
      <type>perspectiveProjWithoutDistortion</type>
      <px>600.0</px>
      <py>601.0</py>
      <u0>320.0</u0>
      <v0>240.0</v0>
    </model>
    <model>
      <type>perspectiveProjWithDistortion</type>
      <px>590.0</px>
      <py>585.0</py>
      <u0>322.0</u0>
      <v0>241.0</v0>
      <kud>-0.1</kud>
      <kdu>0.104</kdu>
    </model>
  </camera>
</root>
"""


def opencv(ext: str, K=K, D=D, size=(640, 480)) -> str:
    """What cv2.FileStorage writes (".yaml", ".xml" or ".json")."""
    fs = cv2.FileStorage("calib" + ext, cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    fs.write("image_width", size[0])
    fs.write("image_height", size[1])
    fs.write("camera_matrix", np.asarray(K, float))
    fs.write("distortion_coefficients", np.asarray(D, float).reshape(1, -1))
    return fs.releaseAndGetString()


FILES = {"ros": ROS, "opencv-yaml": opencv(".yaml"), "opencv-xml": opencv(".xml"),
         "json": opencv(".json"), "visp": VISP}
CAMERA = Intrinsics(590.0, 585.0, 322.0, 241.0, 640, 480)


def refused(text, *words, image_size=None, name="cam.txt"):
    """The message of parsing ``text``, which must fail naming the file and ``words``."""
    with pytest.raises(CalibrationFileError) as exc:
        parse_calibration(text, name, image_size)
    message = str(exc.value)
    assert message.startswith(f"{name}: "), message
    for word in words:
        assert word in message, (word, message)
    return message


@pytest.mark.parametrize("fmt", FILES)
def test_every_format_reads_the_same_camera_whatever_the_file_is_called(fmt, tmp_path):
    path = tmp_path / "calibration.txt"  # the format comes from the content
    path.write_text(FILES[fmt])
    cal = read_calibration(path, image_size=(640, 480))
    assert cal.format == fmt and cal.intrinsics == CAMERA
    expect = [-0.1, 0, 0, 0, 0] if fmt == "visp" else D
    np.testing.assert_array_equal(cal.distortion.coefficients, expect)
    # Written on Windows (CRLF, a byte-order mark): the same camera.
    assert parse_calibration("\ufeff" + FILES[fmt].replace("\n", "\r\n")) == cal


def test_visp_kud_is_opencvs_k1_exactly():
    """vpCameraParameters: u = u0 + px x (1 + kud r^2), r^2 = x^2 + y^2 on the undistorted point."""
    cal = parse_calibration(VISP)
    xy = np.random.default_rng(0).uniform(-0.6, 0.6, (50, 2))
    r2 = (xy ** 2).sum(axis=1, keepdims=True)
    visp_uv = np.array([322.0, 241.0]) + np.array([590.0, 585.0]) * xy * (1 - 0.1 * r2)
    opencv_uv = cal.distortion.distort_pixels(cal.intrinsics.to_pixels(xy), cal.intrinsics)
    np.testing.assert_allclose(opencv_uv, visp_uv, rtol=0, atol=1e-9)


def test_visp_without_distortion_and_several_cameras():
    only = VISP.replace(VISP[VISP.index("    <model>\n      <type>perspectiveProjWithDistortion"):
                             VISP.index("  </camera>")], "")
    cal = parse_calibration(only)
    assert (cal.intrinsics.fu, cal.intrinsics.v0) == (600.0, 240.0) and cal.distortion.is_identity
    small = only.replace("640", "320").replace("480", "240").replace("320.0", "160.0") \
        .replace("240.0", "120.0").replace("<name>Camera", "<name>Small")
    two = only.replace("</root>", small[small.index("  <camera>"):])
    assert parse_calibration(two, image_size=(320, 240)).camera_name == "Small"
    assert parse_calibration(two, image_size=(640, 480)).camera_name == "Camera"
    refused(two, "holds 2 cameras", "Small 320 x 240")
    refused(two, "0 of them", image_size=(800, 600))


def test_the_rational_model_is_read_only_when_it_is_plumb_bob():
    rational = ROS.replace("plumb_bob", "rational_polynomial").replace("cols: 5", "cols: 8") \
        .replace("-5.0e-04, 0.0]", "-5.0e-04, 0.0, 0.0, 0.0, 0.0]")
    np.testing.assert_array_equal(parse_calibration(rational).distortion.coefficients, D)
    refused(rational.replace("0.0, 0.0, 0.0]", "0.0, 0.3, 0.0]"), "k5 = 0.3", "not modelled")
    refused(ROS.replace("plumb_bob", "equidistant"), "'equidistant'", "fisheye", "not modelled")
    refused(opencv(".yaml", D=D + [0.0, 0.01, 0.0]), "k5 = 0.01")
    refused(VISP.replace("perspectiveProjWithDistortion", "ProjWithKannalaBrandtDistortion")
            .replace("perspectiveProjWithoutDistortion", "ProjWithKannalaBrandtDistortion"), "fisheye")


@pytest.mark.parametrize("fmt", FILES)
def test_random_bytes_are_refused(fmt):
    rng = np.random.default_rng(len(fmt))
    refused(rng.bytes(400), "not a text file")
    # Without a NUL byte: still not UTF-8.
    refused(bytes(rng.integers(1, 256, 400, dtype=np.uint8)), "not")
    refused(b"  \n", "empty")


@pytest.mark.parametrize("fmt", FILES)
def test_a_truncated_file_is_refused_or_reads_the_same(fmt):
    """Cut anywhere (every 7th byte), a file either fails with a CalibrationFileError or still
    holds everything (only its tail of whitespace or optional keys was cut)."""
    text = FILES[fmt]
    whole = parse_calibration(text)
    kinds = set()
    for cut in range(0, len(text) - 1, 7):
        try:
            assert parse_calibration(text[:cut], "cut.yaml") == whole, cut
            kinds.add("same")
        except CalibrationFileError as exc:
            assert str(exc).startswith("cut.yaml: ")
            kinds.add("refused")
    assert "refused" in kinds


@pytest.mark.parametrize("fmt, key", [
    ("ros", "camera_matrix"), ("ros", "distortion_coefficients"), ("ros", "image_height"),
    ("opencv-yaml", "camera_matrix"), ("opencv-xml", "distortion_coefficients"),
    ("json", "image_width"), ("visp", "image_width"), ("visp", "px"), ("visp", "kud")])
def test_a_missing_key_is_named(fmt, key):
    text = FILES[fmt]
    if fmt == "visp":
        broken = text.replace(f"<{key}>", f"<no_{key}>").replace(f"</{key}>", f"</no_{key}>")
    elif fmt == "json":
        broken = json.dumps({k: v for k, v in json.loads(text).items() if k != key})
    elif fmt == "opencv-xml":
        broken = text.replace(f"<{key} ", f"<other_{key} ").replace(f"</{key}>", f"</other_{key}>")
    else:
        broken = text.replace(f"{key}:", f"other_{key}:")
    refused(broken, key)


@pytest.mark.parametrize("fmt", ["ros", "opencv-yaml", "opencv-xml", "json"])
def test_a_matrix_of_the_wrong_size_is_refused(fmt):
    if fmt == "ros":
        refused(ROS.replace("data: [590.0, 0.0, 322.0, 0.0,", "data: [590.0, 0.0, 322.0,"),
                "camera_matrix is 3 x 3 but its data holds 8 values")
        refused(ROS.replace("rows: 3\n  cols: 4", "rows: 4\n  cols: 3"), "projection_matrix must be 3 x 4")
        refused(ROS.replace("rows: 1\n  cols: 5", "rows: 1\n  cols: 2").replace("0.02, 1e-03, -5.0e-04, 0.0", "0"),
                "plumb_bob has 5 coefficients")
    else:
        refused(opencv("." + fmt.split("-")[-1], K=np.eye(3)[:2]),
                "camera_matrix must be 3 x 3, got 2 x 3")
        refused(opencv("." + fmt.split("-")[-1], D=[0.1, 0.0]), "holds 2 values", "at least 4")


@pytest.mark.parametrize("fmt", FILES)
def test_non_finite_numbers_and_a_bad_camera_matrix_are_refused(fmt):
    if fmt == "visp":
        refused(VISP.replace("<px>590.0", "<px>nan"), "<px>", "non-finite")
        refused(VISP.replace("<py>585.0", "<py>big"), "must be a number", "'big'")
        refused(VISP.replace("<image_width>640", "<image_width>0"), "<image_width> must be a positive integer")
        refused(VISP.replace("<image_height>480", "<image_height>4.5e2x"), "<image_height> must be a positive integer")
        return
    nan = {"ros": ROS.replace("data: [590.0", "data: [.nan"),
           # OpenCV writes NaN into JSON as .Nan, which is no JSON: Python's NaN is read.
           "json": FILES["json"].replace("590.0", "NaN")}.get(fmt) or \
        opencv("." + fmt.split("-")[-1], K=[[np.nan, 0, 322.0], [0, 585.0, 241.0], [0, 0, 1]])
    refused(nan, "camera_matrix", "non-finite")
    skewed = opencv("." + fmt.split("-")[-1], K=[[590.0, 0.5, 322.0], [0, 585.0, 241.0], [0, 0, 1]]) \
        if fmt != "ros" else ROS.replace("data: [590.0, 0.0,", "data: [590.0, 0.5,")
    refused(skewed, "skew 0.5")


@pytest.mark.parametrize("fmt", FILES)
def test_a_calibration_for_another_image_size_is_refused(fmt):
    refused(FILES[fmt], "for 640 x 480 images", "the scene renders 320 x 240", image_size=(320, 240))


def test_a_lens_that_folds_the_image_is_refused():
    """ViSP's tutorial camera (tutorial/image/camera.xml: kud = -0.267 at px = 537, 640 x 480): the
    one-coefficient model's distorted radius peaks at 0.745 before the image corner (0.79)."""
    folded = VISP.replace("<kud>-0.1", "<kud>-0.267").replace("<px>590.0", "<px>537.0") \
        .replace("<py>585.0", "<py>537.4")
    refused(folded, "must not fold the image")


def test_files_that_are_no_calibration_are_named(tmp_path):
    refused("- 1\n- 2\n", "holds a list")
    refused("<svg><g/></svg>", "root is <svg>")
    refused("[1, 2", "not valid YAML", "line 1")
    refused(b"{\"image_width\": 640,", "not valid JSON")
    with pytest.raises(CalibrationFileError, match="not found"):
        read_calibration(tmp_path / "none.yaml")
    with pytest.raises(CalibrationFileError, match="is a folder"):
        read_calibration(tmp_path)


def _run(task: Path, out: Path, *overrides) -> int:
    args = [str(task), "--out", str(out), "--quiet", "--no-figures", "--rerun", "off"]
    for item in overrides:
        args += ["--set", item]
    return runner.main(args)


FAST = ['scene.plant="free"', 'controller.kind="ibvs"', 'features.source="exact"',
        "controller.max_iterations=3"]


@pytest.mark.parametrize("fmt", ["random", *FILES])
def test_vsrl_run_exits_2_naming_the_file(fmt, tmp_path, capsys):
    """Random bytes, or a file of each format cut in half."""
    bad = tmp_path / "cam.yaml"
    if fmt == "random":
        bad.write_bytes(np.random.default_rng(0).bytes(300))
    else:
        bad.write_text(FILES[fmt][:len(FILES[fmt]) // 2])
    code = _run(REPO / "tasks/6_3_ibvs.toml", tmp_path / "out", *FAST, f'camera.calibration_file="{bad}"')
    assert code == runner.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "camera.calibration_file" in err and f"{bad}: " in err and "Traceback" not in err


def test_config_toml_names_the_file_absolutely_and_reruns_from_anywhere(tmp_path, monkeypatch):
    task_dir, elsewhere = tmp_path / "task", tmp_path / "elsewhere"
    task_dir.mkdir()
    elsewhere.mkdir()
    (task_dir / "cam.yaml").write_text(ROS)
    task = task_dir / "t.toml"
    task.write_text((REPO / "tasks/6_3_ibvs.toml").read_text())
    monkeypatch.chdir(task_dir)
    assert _run(Path("t.toml"), tmp_path / "a", *FAST, 'camera.calibration_file="cam.yaml"') == \
        runner.EXIT_NOT_CONVERGED
    camera = tomllib.loads((tmp_path / "a/config.toml").read_text())["camera"]
    assert camera["calibration_file"] == str((task_dir / "cam.yaml").resolve())
    assert not {"distortion", "fx", "fy", "cx", "cy"} & set(camera)
    monkeypatch.chdir(elsewhere)
    assert _run(tmp_path / "a/config.toml", tmp_path / "b") == runner.EXIT_NOT_CONVERGED
    assert (tmp_path / "a/trajectory.csv").read_bytes() == (tmp_path / "b/trajectory.csv").read_bytes()


def test_the_examples_of_docs_camera_md_read():
    import re
    import textwrap

    doc = (REPO / "docs/camera.md").read_text()
    section = doc[doc.index("## Calibration files"):doc.index("## How exact")]
    blocks = re.findall(r"```(\w+)\n(.*?)```", section, re.DOTALL)
    formats = [parse_calibration(textwrap.dedent(body), f"camera.md {lang}", (640, 480)).format
               for lang, body in blocks]
    assert formats == ["ros", "opencv-yaml", "opencv-xml", "json", "visp"]


def test_every_relative_file_of_a_task_is_written_absolute(tmp_path):
    from vsrl.servo.config import load_text, to_toml
    from vsrl.servo.env import absolute_paths

    for name in ("scene.xml", "cam.yaml", "policy.json"):
        (tmp_path / name).write_text("x")
    text = ('[scene]\nmodel_file = "scene.xml"\n[camera]\ncalibration_file = "cam.yaml"\n'
            '[controller]\npolicy = "policy.json"\n')
    task = tmp_path / "t.toml"
    cfg = load_text(text, str(task))
    again = load_text(to_toml(absolute_paths(cfg, str(task))), "elsewhere/config.toml")
    assert again.scene.model_file == str(tmp_path / "scene.xml")
    assert again.camera.calibration_file == str(tmp_path / "cam.yaml")
    assert again.controller.policy == str(tmp_path / "policy.json")
    # A name that resolves to nothing stays as given (the build reports it).
    missing = load_text('[camera]\ncalibration_file = "none.yaml"\n', str(task))
    assert absolute_paths(missing, str(task)).camera.calibration_file == "none.yaml"
