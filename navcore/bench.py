"""Benchmarks: `python -m navcore bench` prints one JSON object per line
{"name", "value", "unit", ...}. Everything runs on one core (OpenCV threads set to 1)."""

from __future__ import annotations

import argparse
import json
import time

import cv2
import numpy as np

from navcore.config import (CameraConfig, CraterConfig, DetectorConfig, MapConfig, PlaneConfig,
                            RockFieldConfig, SizeFrequencyConfig, StereoNoiseConfig,
                            TerrainConfig)
from navcore.detect import Detector
from navcore.geometry import Intrinsics, nadir_pose
from navcore.mapping import MultiResolutionMap
from navcore.sim.raycast import HeightfieldCaster
from navcore.sim.sensors import SimulatedRangeSensor
from navcore.sim.terrain import World, generate_world
from navcore.types import PoseStamped


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--repeat", type=int, default=10, help="timed repetitions per figure")
    p.add_argument("--only", choices=["range", "fusion", "detect", "render", "vio", "vision"],
                   help="one group only")
    p.add_argument("--mission", help="vision: stereo mission (default stereo_rockfield.yaml)")
    p.add_argument("--frames", type=int, default=120, help="vision: sensor frames to process")


def _emit(name: str, value: float, unit: str, **extra) -> None:
    print(json.dumps({"name": name, "value": round(value, 3), "unit": unit, **extra}), flush=True)


def _best_ms(fn, repeat: int) -> tuple[float, float]:
    """(median, min) wall time of fn() [ms] after one warm-up call."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times)), float(np.min(times))


def rock_world(resolution: float, seed: int = 1) -> World:
    """30 m x 30 m on a 5° plane with power-law rocks 10-60 cm, 0.3 rocks/m²."""
    return generate_world(TerrainConfig(
        size=(30.0, 30.0), resolution=resolution, plane=PlaneConfig(slope_deg=5.0),
        rocks=RockFieldConfig(density=0.3, sfd=SizeFrequencyConfig(d_min=0.1, d_max=0.6)),
        seed=seed))


def bench_range(repeat: int) -> SimulatedRangeSensor:
    """Simulated range image per VGA frame on a 1 cm DEM of 30 m x 30 m."""
    world = rock_world(0.01)
    sensor = SimulatedRangeSensor(HeightfieldCaster(world.dem), Intrinsics.from_config(CameraConfig()),
                                  StereoNoiseConfig(), np.random.default_rng(0))
    pose = PoseStamped(0, nadir_pose(15.0, 15.0, float(world.dem.height_at(15.0, 15.0)) + 5.5, 0.4))
    med, best = _best_ms(lambda: sensor.measure(pose), repeat)
    _emit("sim_range_image_vga_1cm_dem", med, "ms/frame", min=round(best, 3))
    med, best = _best_ms(lambda: sensor.true_depth(pose), repeat)
    _emit("raycast_vga_1cm_dem", med, "ms/frame", min=round(best, 3),
          complex_fraction=round(sensor.caster.last_complex_fraction, 3))
    return sensor


def bench_fusion(repeat: int, sensor: SimulatedRangeSensor | None) -> None:
    """Fusing one 640x480 range image into a 3-layer 512x512 map."""
    if sensor is None:
        world = rock_world(0.02)
        sensor = SimulatedRangeSensor(HeightfieldCaster(world.dem),
                                      Intrinsics.from_config(CameraConfig()),
                                      StereoNoiseConfig(), np.random.default_rng(0))
    dem = sensor.caster.dem
    pose = PoseStamped(0, nadir_pose(15.0, 15.0, float(dem.height_at(15.0, 15.0)) + 5.5, 0.4))
    image = sensor.measure(pose)
    mmap = MultiResolutionMap(MapConfig(layers=3, resolution=0.06, size=512))
    mmap.move_to(15.0, 15.0)
    n_points = image.points_world.shape[0] * image.points_world.shape[1]
    med, best = _best_ms(lambda: mmap.fuse(image), repeat)
    _emit("map_fusion_points_per_s", n_points / (med / 1e3), "points/s",
          ms_per_frame=round(med, 3), points=n_points)


def full_map(seed: int = 2) -> MultiResolutionMap:
    """A fully observed 512 x 512 map (6 cm) of rocky terrain: a boulder field over the
    west half, a steep-walled crater in the east, small rocks everywhere; 9 noisy samples
    per finest cell from a 2 cm DEM."""
    boulders = RockFieldConfig(density=1.0, sfd=SizeFrequencyConfig(d_min=0.6, d_max=1.5),
                               region=(0.0, 0.0, 14.0, 31.0))
    pebbles = RockFieldConfig(density=0.15, sfd=SizeFrequencyConfig(d_min=0.12, d_max=0.4))
    cfg = TerrainConfig(size=(31.0, 31.0), resolution=0.02, plane=PlaneConfig(slope_deg=5.0),
                        craters=[CraterConfig(x=23.0, y=16.0, radius=6.0, depth=3.0,
                                              rim_height=0.5, wall_deg=35.0)],
                        rocks=[boulders, pebbles], seed=seed)
    world = generate_world(cfg)
    mmap = MultiResolutionMap(MapConfig(layers=3, resolution=0.06, size=512))
    mmap.move_to(15.36, 15.36)
    rng = np.random.default_rng(seed)
    xs, ys = world.dem.cell_centers()
    X, Y = np.meshgrid(xs, ys)
    Z = world.dem.height_m
    pts = np.stack([X.ravel(), Y.ravel(), Z.ravel() + rng.normal(0, 0.005, Z.size)], 1)
    mmap.fuse_points(pts.astype(np.float32), np.full(Z.size, 2.5e-5, np.float32),
                     np.full(Z.size, 0.02, np.float32))
    return mmap


def flight_map() -> MultiResolutionMap:
    """The map the demo mission (missions/rockfield.yaml) leaves after its flight."""
    from pathlib import Path

    from navcore.config import load_mission
    from navcore.depth import range_image
    from navcore.pipeline import Pipeline
    from navcore.sim.source import SimulatedFlight

    mission = load_mission(Path(__file__).resolve().parent.parent / "missions" / "rockfield.yaml")
    pipe = Pipeline(mission)
    for frame in SimulatedFlight(mission).depth_frames():
        pipe.map.move_to(*frame.pose.position[:2])
        pipe.map.fuse(range_image(frame, mission.stereo_noise))
    return pipe.map


def bench_detect(repeat: int) -> None:
    """Detection on 512 x 512 maps with and without the early exit: the demo flight's map
    (rock field, partly observed) and a fully observed boulder field with a crater."""
    for name, mmap in (("flight", flight_map()), ("full", full_map())):
        _detect_pair(name, mmap, repeat)


def _detect_pair(name: str, mmap: MultiResolutionMap, repeat: int) -> None:
    for early in (True, False):
        det = Detector(DetectorConfig(roughness_max=0.05, early_exit=early))
        lmap = det.run(mmap)
        med, best = _best_ms(lambda: det.run(mmap), repeat)
        labels = np.bincount(lmap.label.ravel(), minlength=4).tolist()
        _emit(f"detect_512_{name}_{'early_exit' if early else 'all_layers'}", med, "ms",
              min=round(best, 3), cells_evaluated=lmap.cells_evaluated, labels=labels,
              sites=len(lmap.sites))


def main(args: argparse.Namespace) -> int:
    cv2.setNumThreads(1)
    sensor = None
    if args.only in (None, "range"):
        sensor = bench_range(args.repeat)
    if args.only in (None, "fusion"):
        bench_fusion(args.repeat, sensor)
    if args.only in (None, "detect"):
        bench_detect(args.repeat)
    if args.only in (None, "render", "vio", "vision"):
        from navcore import bench_vision

        bench_vision.main(args)
    return 0
