"""Keyframe selection: image overlap on hand cases, the overlap / tracked-feature rule on a
synthetic nadir flight at constant speed, the window and the pose update."""

from __future__ import annotations

import math

import numpy as np
import pytest

from navcore.config import CameraConfig, KeyframeConfig
from navcore.errors import InvalidInput
from navcore.estimator.keyframes import Keyframe, KeyframeBuffer, image_overlap
from navcore.geometry import Intrinsics, ground_footprint, nadir_pose
from navcore.types import PoseStamped

VGA = Intrinsics.from_config(CameraConfig())
SMALL = Intrinsics.from_config(CameraConfig(width=64, height=48, hfov_deg=90.0))  # f = 32
GRID_STEP = 1.0 / 128  # overlap resolution: 128 sample columns


def test_overlap_identity_is_one():
    T = nadir_pose(3.0, -2.0, 10.0, yaw_rad=0.4)
    assert image_overlap(T, T, VGA, 10.0) == 1.0


def test_overlap_translation_by_one_footprint_is_zero_and_half_is_half():
    width_m, height_m = ground_footprint(VGA, 10.0)
    a = nadir_pose(0.0, 0.0, 10.0)
    assert image_overlap(a, nadir_pose(width_m, 0.0, 10.0), VGA, 10.0) == 0.0
    assert image_overlap(a, nadir_pose(0.0, height_m, 10.0), VGA, 10.0) == 0.0
    assert image_overlap(a, nadir_pose(width_m / 2, 0.0, 10.0), VGA, 10.0) == 0.5
    assert image_overlap(a, nadir_pose(0.0, -height_m / 2, 10.0), VGA, 10.0) == 0.5


@pytest.mark.parametrize("x_m", [0.7, 2.3, 5.0])
def test_overlap_of_a_translation_along_image_x(x_m):
    # 1 - x f / (W d), to the grid's resolution
    d = 8.0
    expected = 1.0 - x_m * VGA.f / (VGA.width * d)
    got = image_overlap(nadir_pose(0, 0, d), nadir_pose(x_m, 0, d), VGA, d)
    assert got == pytest.approx(expected, abs=GRID_STEP / 2 + 1e-12)


def test_overlap_uses_the_plane_distance_not_the_camera_height():
    # the same 2 m shift over a plane 20 m away overlaps twice as much of the width
    a, b = nadir_pose(0, 0, 10.0), nadir_pose(2.0, 0, 10.0)
    shift_10 = 1 - image_overlap(a, b, VGA, 10.0)
    shift_20 = 1 - image_overlap(a, b, VGA, 20.0)
    assert shift_10 == pytest.approx(2 * shift_20, abs=GRID_STEP)


def test_overlap_rotation_by_180_deg_about_the_optical_axis_is_one():
    a = nadir_pose(1.0, 2.0, 10.0)
    b = a @ np.diag([-1.0, -1.0, 1.0, 1.0])  # camera x, y flipped: 180° about camera z
    assert image_overlap(a, b, VGA, 10.0) == 1.0


def test_overlap_camera_facing_away_sees_nothing():
    a = nadir_pose(0, 0, 10.0)
    b = a @ np.diag([1.0, -1.0, -1.0, 1.0])  # 180° about camera x: looks up
    assert image_overlap(a, b, VGA, 10.0) == 0.0


@pytest.mark.parametrize("d", [0.0, -1.0, math.nan])
def test_overlap_rejects_bad_distance(d):
    T = nadir_pose(0, 0, 10.0)
    with pytest.raises(InvalidInput, match="distance_m"):
        image_overlap(T, T, VGA, d)


# ----------------------------------------------------------------------- buffer rule
HEIGHT_M = 10.0
STEP_M = 0.04 * 64 * HEIGHT_M / 32  # 4 % of the footprint width per frame
IMAGE = np.zeros((SMALL.height, SMALL.width), np.uint8)


def frame(k: int, ids: np.ndarray, x_m: float | None = None,
          lrf_m: float = HEIGHT_M) -> Keyframe:
    x = k * STEP_M if x_m is None else x_m
    uv = np.zeros((len(ids), 2), np.float32)
    return Keyframe(k * 100_000_000, IMAGE, PoseStamped(k * 100_000_000,
                    nadir_pose(x, 0.0, HEIGHT_M)), np.asarray(ids, np.int64), uv, lrf_m)


def selected(buffer: KeyframeBuffer, frames: list[Keyframe]) -> list[int]:
    return [k for k, f in enumerate(frames) if buffer.consider(f)]


ALL_IDS = np.arange(100)


def test_constant_speed_gives_a_keyframe_every_third_frame():
    # overlap after k frames: 1 - 0.04 k; below max_overlap 0.9 first at k = 3 (0.88)
    buffer = KeyframeBuffer(KeyframeConfig(), SMALL)
    frames = [frame(k, ALL_IDS) for k in range(40)]
    assert selected(buffer, frames) == list(range(0, 40, 3))
    assert [kf.t_ns for kf in buffer.keyframes] == [f.t_ns for f in frames[12:40:3]]


def test_keyframe_spacing_follows_the_lrf_distance():
    # terrain 18 m away: 0.04 · 10/18 = 2.2 % per frame, below 0.9 first at k = 5 (0.889)
    buffer = KeyframeBuffer(KeyframeConfig(), SMALL)
    frames = [frame(k, ALL_IDS, lrf_m=18.0) for k in range(21)]
    assert selected(buffer, frames) == [0, 5, 10, 15, 20]


def test_lrf_dropout_uses_the_last_known_distance():
    buffer = KeyframeBuffer(KeyframeConfig(), SMALL)
    frames = [frame(k, ALL_IDS, lrf_m=HEIGHT_M if k == 0 else math.nan) for k in range(13)]
    assert selected(buffer, frames) == [0, 3, 6, 9, 12]


def test_no_keyframe_before_any_lrf_distance_is_known():
    buffer = KeyframeBuffer(KeyframeConfig(), SMALL)
    frames = [frame(k, ALL_IDS, lrf_m=math.nan) for k in range(8)]
    assert selected(buffer, frames) == [0]


def test_hover_adds_no_keyframes():
    buffer = KeyframeBuffer(KeyframeConfig(), SMALL)
    frames = [frame(k, ALL_IDS, x_m=5.0) for k in range(30)]
    assert selected(buffer, frames) == [0]


def test_too_few_tracked_features_wait_until_min_overlap_forces_a_keyframe():
    # 5 ids shared by all frames < min_tracked 20: no keyframe at 0.88 overlap; forced
    # when the next frame would fall below min_overlap 0.5: 1 - 0.04 (k + 1) < 0.5 at k = 12
    cfg = KeyframeConfig(min_overlap=0.5)
    buffer = KeyframeBuffer(cfg, SMALL)
    frames = [frame(k, np.r_[np.arange(5), 1000 * (k + 1) + np.arange(50)]) for k in range(30)]
    assert selected(buffer, frames) == [0, 12, 24]


def test_features_must_be_tracked_in_every_keyframe_of_the_window():
    # keyframes 0, 3, 6, 9 (all ids); the frames after keep ids 50-99 only, which keyframe
    # 0 lacks -> tracked count 0 while keyframe 0 is in the window of 4, 50 after it leaves
    cfg = KeyframeConfig(window=4)
    buffer = KeyframeBuffer(cfg, SMALL)
    first = [frame(0, np.arange(50)), *[frame(k, ALL_IDS) for k in range(1, 10)]]
    later = [frame(k, np.arange(50, 100)) for k in range(10, 14)]
    assert selected(buffer, first) == [0, 3, 6, 9]
    # with keyframe 0 still in the window, frame 12 (overlap 0.88) is not taken
    assert selected(buffer, later) == []
    cfg3 = KeyframeConfig(window=3)
    buffer3 = KeyframeBuffer(cfg3, SMALL)
    assert selected(buffer3, first) == [0, 3, 6, 9]
    assert [10 + k for k, f in enumerate(later) if buffer3.consider(f)] == [12]


def test_buffer_rolls_and_window_excludes_the_current_frame():
    cfg = KeyframeConfig(buffer=5, window=3)
    buffer = KeyframeBuffer(cfg, SMALL)
    frames = [frame(k, ALL_IDS) for k in range(31)]
    selected(buffer, frames)
    kf_times = [kf.t_ns for kf in buffer.keyframes]
    assert kf_times == [f.t_ns for f in frames[18:31:3]]
    current = buffer.keyframes[-1]
    assert [kf.t_ns for kf in buffer.window(current)] == kf_times[1:4]
    other = frame(31, ALL_IDS)
    assert [kf.t_ns for kf in buffer.window(other)] == kf_times[2:5]


def test_update_poses_replaces_matching_keyframes():
    buffer = KeyframeBuffer(KeyframeConfig(), SMALL)
    selected(buffer, [frame(k, ALL_IDS) for k in range(7)])  # keyframes 0, 3, 6
    t3 = buffer.keyframes[1].t_ns
    refined = [PoseStamped(t3, nadir_pose(1.0, 2.0, 3.0)), PoseStamped(-5, np.eye(4))]
    assert buffer.update_poses(refined) == 1
    np.testing.assert_array_equal(buffer.keyframes[1].pose.T_world_camera,
                                  nadir_pose(1.0, 2.0, 3.0))
    np.testing.assert_array_equal(buffer.keyframes[0].pose.T_world_camera,
                                  nadir_pose(0.0, 0.0, HEIGHT_M))
