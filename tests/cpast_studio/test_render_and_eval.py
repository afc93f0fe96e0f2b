"""ns-render and ns-eval on a tiny run of the demo scene (2 steps, 48-pixel photos, few samples)."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import cv2  # before anything imports pycolmap
import numpy as np
import pytest
import torch

from cpast_studio.utils.camera_paths import look_at, orbit_cameras, pinhole_cameras, read_camera_path, scene_up_axis
from cpast_studio.utils.errors import CpastUserError

pytestmark = pytest.mark.slow  # trains a model, then runs ns-render and ns-eval: not in the fast subset (docs/dependencies.md)

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "examples" / "theater"
EVAL_PHOTOS = ("img_000.png", "img_004.jpg")  # a gray and a color photo held out
TINY_RUN_FLAGS = (
    "--max-num-iterations", 2, "--mesh-resolution", 0, "--vis", "none", "--machine.device-type", "cpu",
    "--steps-per-eval-batch", 0, "--pipeline.datamanager.train-num-rays-per-batch", 64,
    "--pipeline.datamanager.dataparser.max-image-size", 48,
    "--pipeline.datamanager.dataparser.eval-image-names", *EVAL_PHOTOS,
    "--pipeline.model.num-samples", 16, "--pipeline.model.num-importance", 8,
    "--pipeline.model.num-upsample-steps", 1, "--pipeline.model.num-background-samples", 4,
)


def run_command(*args, check=True):
    result = subprocess.run(
        [*map(str, args)], capture_output=True, text=True, cwd=REPO, timeout=300,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    if check and result.returncode != 0:
        raise AssertionError(f"{args[:3]} failed ({result.returncode}):\n{result.stdout}\n{result.stderr}")
    return result


def ns_render(*args, check=True):
    return run_command(sys.executable, "-m", "cpast_studio.scripts.render", *args, check=check)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    output_dir = tmp_path_factory.mktemp("runs")
    run_command(
        Path(sys.executable).parent / "ns-train", "neus-w-fast", "--data", DEMO, "--output-dir", output_dir,
        "--experiment-name", "t", "--timestamp", "r", *TINY_RUN_FLAGS,
    )
    return output_dir / "t" / "neus-w-fast" / "r"


@pytest.fixture(scope="module")
def pipeline(run_dir):
    from cpast_studio.utils.eval_utils import eval_setup

    return eval_setup(run_dir / "config.yml", device_type="cpu")[1]


@pytest.fixture(scope="module")
def eval_renders(run_dir, tmp_path_factory):
    output_dir = tmp_path_factory.mktemp("eval_renders")
    ns_render("--load-config", run_dir / "config.yml", "--output-dir", output_dir, "--cameras", "eval", "--downscale", 4)
    return output_dir


def read_rgb(path):
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None, f"{path} is not a readable picture"
    return image[..., ::-1]


def test_eval_views_are_rendered_at_a_quarter_of_the_camera_size(eval_renders, pipeline):
    cameras = pipeline.datamanager.eval_cameras
    for index, photo in enumerate(pipeline.datamanager.eval_dataparser_outputs.image_filenames):
        size = (round(int(cameras.height[index]) / 4), round(int(cameras.width[index]) / 4))
        for output in ("rgb", "normal", "depth"):
            picture = read_rgb(eval_renders / f"{photo.stem}_{output}.png")
            assert picture.shape == (*size, 3), output
    assert len(list(eval_renders.glob("*.png"))) == 3 * len(EVAL_PHOTOS)


def test_orbit_renders_the_requested_number_of_views(run_dir, tmp_path):
    ns_render(
        "--load-config", run_dir / "config.yml", "--output-dir", tmp_path, "--cameras", "orbit",
        "--num-orbit-views", 3, "--downscale", 8, "--rendered-output-names", "rgb", "depth",
    )
    names = sorted(path.name for path in tmp_path.glob("*.png"))
    assert names == sorted(f"orbit_{index:03d}_{output}.png" for index in range(3) for output in ("rgb", "depth"))


def orbit_template():
    """One 40 x 30 camera with f = 50."""
    one = torch.ones(1)
    pose = look_at(torch.tensor([[3.0, 0.0, 0.0]]), torch.zeros(3), torch.tensor([0.0, 0.0, 1.0]))
    return pinhole_cameras(pose, 50 * one, 50 * one, 20 * one, 15 * one, torch.tensor([40]), torch.tensor([30]))


def test_orbit_circles_the_up_axis_at_20_degrees_and_frames_the_sphere():
    template = orbit_template()
    up = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    cameras = orbit_cameras(template, up, num_views=8, sphere_radius=1.0)
    positions = cameras.camera_to_worlds[:, :, 3].double()  # [8, 3]
    distances = positions.norm(dim=-1)
    assert torch.allclose(distances, distances[0].expand(8), atol=1e-5)
    elevations = torch.rad2deg(torch.asin(positions[:, 2] / distances))
    assert torch.allclose(elevations, torch.full((8,), 20.0, dtype=torch.float64), atol=1e-3)
    forward = cameras.camera_to_worlds[:, :, 2].double()
    assert torch.allclose(forward, -positions / distances[:, None], atol=1e-5)  # looking at the center
    assert (cameras.camera_to_worlds[:, 2, 1] < 0).all()  # image down (+y) points down the world (-z)
    half_fov = math.atan(min(40 / (2 * 50.0), 30 / (2 * 50.0)))
    assert float(distances[0]) * math.sin(half_fov) > 1.0  # the unit sphere fits the image
    assert int(cameras.width[0]) == 40 and float(cameras.fx[0]) == 50.0


def camera_path_from_eval_camera(run_dir, pipeline, index, path, square=False):
    """A camera path file of eval camera `index`, mapped back to the COLMAP world frame with the
    inverse of the run's dataparser transform."""
    transform = json.loads((run_dir / "dataparser_transforms.json").read_text())
    rotation, translation = np.asarray(transform["transform"])[:, :3], np.asarray(transform["transform"])[:, 3]
    cameras = pipeline.datamanager.eval_cameras
    normalized = cameras.camera_to_worlds[index].double().numpy()  # [3, 4]
    pose = np.empty((3, 4))
    pose[:, :3] = rotation.T @ normalized[:, :3]
    pose[:, 3] = rotation.T @ (normalized[:, 3] / transform["scale"] - translation)
    if square:
        pose = np.vstack([pose, [0.0, 0.0, 0.0, 1.0]])
    frame = {"camera_to_world": pose.tolist(), **{key: float(getattr(cameras, key)[index]) for key in ("fx", "fy", "cx", "cy")}}
    path.write_text(json.dumps({"width": int(cameras.width[index]), "height": int(cameras.height[index]), "frames": [frame]}))
    return path


def test_a_camera_path_of_an_eval_camera_renders_the_eval_view(run_dir, pipeline, eval_renders, tmp_path):
    path = camera_path_from_eval_camera(run_dir, pipeline, 1, tmp_path / "path.json", square=True)
    ns_render("--load-config", run_dir / "config.yml", "--output-dir", tmp_path / "out", "--camera-path-file", path, "--downscale", 4)
    stem = pipeline.datamanager.eval_dataparser_outputs.image_filenames[1].stem
    for output in ("rgb", "normal"):
        from_path = read_rgb(tmp_path / "out" / f"path_000_{output}.png").astype(int)
        from_eval = read_rgb(eval_renders / f"{stem}_{output}.png").astype(int)
        assert from_path.shape == from_eval.shape
        assert np.abs(from_path - from_eval).max() <= 2, output


def test_the_camera_path_is_mapped_into_the_normalized_frame(run_dir, pipeline, tmp_path):
    outputs = pipeline.datamanager.train_dataparser_outputs
    camera_path = read_camera_path(camera_path_from_eval_camera(run_dir, pipeline, 0, tmp_path / "path.json"))
    cameras = camera_path.to_normalized_cameras(outputs.dataparser_transform.double().numpy(), outputs.dataparser_scale)
    expected = pipeline.datamanager.eval_cameras.camera_to_worlds[0]
    assert torch.allclose(cameras.camera_to_worlds[0], expected, atol=1e-5)
    assert float(scene_up_axis(pipeline.datamanager.train_cameras)[2]) > 0.9  # the dataparser's up is +z


@pytest.mark.parametrize(
    "content, complaint",
    [
        ("{not json", "not valid JSON"),
        ('{"width": 8, "height": 6}', "'frames'"),
        ('{"width": 0, "height": 6, "frames": [{}]}', "'width'"),
        ('{"width": 8, "height": 6, "frames": [{"camera_to_world": [[1, 0, 0]], "fx": 5, "fy": 5}]}', "frame 0: 'camera_to_world'"),
        ('{"width": 8, "height": 6, "frames": [{"camera_to_world": [[2,0,0,0],[0,1,0,0],[0,0,1,0]], "fx": 5, "fy": 5}]}', "not orthonormal"),
        ('{"width": 8, "height": 6, "frames": [{"camera_to_world": [[1,0,0,0],[0,1,0,0],[0,0,1,0]], "fy": 5}]}', "'fx'"),
    ],
)
def test_bad_camera_path_files_are_refused_with_a_reason(tmp_path, content, complaint):
    path = tmp_path / "path.json"
    path.write_text(content)
    with pytest.raises(CpastUserError, match=complaint) as error:
        read_camera_path(path)
    assert str(path) in str(error.value) and "\n" not in str(error.value)


def test_a_malformed_camera_path_file_exits_2_with_one_line_naming_it(run_dir, tmp_path):
    path = tmp_path / "broken path.json"
    path.write_text('{"width": 8, "height": 6, "frames": "none"}')
    result = ns_render("--load-config", run_dir / "config.yml", "--camera-path-file", path, check=False)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and lines[0].startswith("error:")


def test_eval_scores_every_held_out_view_with_its_gray_flag(run_dir, pipeline, tmp_path):
    output = tmp_path / "scores" / "eval.json"
    result = run_command(sys.executable, "-m", "cpast_studio.scripts.eval", "--load-config", run_dir / "config.yml", "--output-path", output)
    scores = json.loads(output.read_text())
    datamanager = pipeline.datamanager
    assert scores["step"] == 1 and scores["num_views"] == datamanager.num_eval_images == len(EVAL_PHOTOS)
    assert math.isfinite(scores["psnr"]) and 0.0 < scores["psnr"] and -1.0 <= scores["ssim"] <= 1.0
    assert [view["name"] for view in scores["views"]] == list(EVAL_PHOTOS)
    assert [view["gray"] for view in scores["views"]] == datamanager.eval_is_gray.tolist() == [True, False]
    assert all(math.isfinite(view["psnr"]) and math.isfinite(view["ssim"]) for view in scores["views"])
    assert scores["psnr"] == pytest.approx(np.mean([view["psnr"] for view in scores["views"]]))
    for index, photo in enumerate(EVAL_PHOTOS):
        picture = read_rgb(tmp_path / "scores" / "eval_images" / f"{Path(photo).stem}.png")
        height, width = int(datamanager.eval_cameras.height[index]), int(datamanager.eval_cameras.width[index])
        assert picture.shape == (height, 2 * width, 3)
    assert "img_004.jpg" in result.stdout and "mean" in result.stdout


def test_gray_views_are_scored_in_luminance_and_color_views_in_rgb():
    """ns-eval's comparison of one view: a gray photo records the Rec. 709 luminance of what it
    sees, so a colored rendering with that luminance scores perfectly against it; the same pixels
    taken for a color photo score badly, and so does a gray photo of other weights (the mean)."""
    from types import SimpleNamespace

    from cpast_studio.data.batch import BatchKey
    from cpast_studio.scripts.eval import evaluate_view
    from cpast_studio.utils.colors import luminance

    rendered = torch.rand(12, 16, 3, generator=torch.Generator().manual_seed(0)) * torch.tensor([0.9, 0.5, 0.3]) + 0.05

    def score(photo, is_gray):
        batch = {BatchKey.IMAGE: photo, "valid": torch.ones(12, 16, dtype=torch.bool), BatchKey.IS_GRAY: torch.tensor(is_gray)}
        datamanager = SimpleNamespace(eval_cameras=None, eval_image_batch=lambda index: batch)
        model = SimpleNamespace(get_outputs_for_camera=lambda cameras, index: {"rgb": rendered})
        return evaluate_view(SimpleNamespace(datamanager=datamanager, model=model), 0, "photo.png")[0]

    gray_photo = luminance(rendered)[..., None].expand(-1, -1, 3)  # [h, w, 3], as the dataparser stores gray photos
    as_gray = score(gray_photo, True)
    assert as_gray.gray and as_gray.psnr > 60 and as_gray.ssim > 0.999
    as_color = score(gray_photo, False)
    assert not as_color.gray and as_color.psnr < 20
    assert score(rendered.mean(dim=-1, keepdim=True).expand(-1, -1, 3), True).psnr < 35
