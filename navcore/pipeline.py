"""Wires the stages: range images -> map -> detector -> site memory -> queries. No I/O."""

from __future__ import annotations

from navcore.config import Mission
from navcore.detect import Detector, LandingMap
from navcore.mapping import MultiResolutionMap
from navcore.query import QueryResult, SiteMemory, query
from navcore.timing import StageTimer
from navcore.types import RangeImage


class Pipeline:
    """Map building runs on every frame; detection every `pipeline.detect_period` seconds
    (to refresh the remembered sites) and whenever asked."""

    def __init__(self, mission: Mission, mmap: MultiResolutionMap | None = None,
                 memory: SiteMemory | None = None):
        self.mission = mission
        self.map = mmap or MultiResolutionMap(mission.map)
        self.detector = Detector(mission.detector)
        self.memory = memory or SiteMemory()
        self.landing: LandingMap | None = None
        self.timer = StageTimer()
        self.t_ns = 0
        self._last_detect_ns: int | None = None

    def feed(self, image: RangeImage) -> bool:
        """Move the window under the vehicle and fuse one range image; True when the
        periodic detection ran on this frame (the landing map and sites changed)."""
        self.t_ns = image.t_ns
        with self.timer.stage("map"):
            x, y = image.pose.position[:2]
            self.map.move_to(float(x), float(y))
            self.map.fuse(image)
        period_ns = int(self.mission.pipeline.detect_period * 1e9)
        if self._last_detect_ns is None or image.t_ns - self._last_detect_ns >= period_ns:
            self.detect()
            return True
        return False

    def detect(self) -> LandingMap:
        """Run the detector on the current map and refresh the site memory."""
        with self.timer.stage("detect"):
            self.landing = self.detector.run(self.map, self.t_ns)
            self.memory.update(self.landing, self.mission.query.merge_distance)
        self._last_detect_ns = self.t_ns
        return self.landing

    def query(self, x: float, y: float, radius: float, emergency: bool = False) -> QueryResult:
        """Landing sites in a circle (detects first when the map changed since)."""
        if self.landing is None or self._last_detect_ns != self.t_ns:
            self.detect()
        with self.timer.stage("query"):
            return query(self.landing, self.memory, x, y, radius, self.mission.query,
                         self.mission.detector, emergency)
