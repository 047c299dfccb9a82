"""The Tracker protocol: everything the runtime asks of a tracker."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from rgs_edge.core.types import Frame, Mask, Pose, TrackResult

# (frame_id, t_sensor_s, pose) rows, as the TUM writer takes them.
PoseRows = list[tuple[int, float, Pose]]


@runtime_checkable
class Tracker(Protocol):
    """Thread ownership: created, called and closed by the tracker stage thread only."""

    def track(self, frame: Frame, mask: Mask | None) -> TrackResult:
        """Track one frame; mask.dynamic (H,W) bool marks pixels whose keypoints are dropped."""
        ...

    def upkeep(self) -> None:
        """Map work the last track() left until its result was handed on (the tracker stage
        calls it then); track() and the readers below do what is still due first."""
        ...

    def reset(self) -> None: ...

    def final_trajectory(self) -> PoseRows | None:
        """Every tracked frame's refined pose (after BA/loops), or None when the tracker refines
        nothing (the online trajectory then stays the run's trajectory)."""
        ...

    def keyframe_poses(self) -> PoseRows | None:
        """The keyframes' refined poses, or None when the tracker keeps no keyframes."""
        ...

    def close(self) -> None:
        """End the tracker's own worker threads; called after the two reads above."""
        ...

    def counts(self) -> dict[str, int]:
        """Counters of the tracker's upkeep for run.json (`tracker_counts`: keyframes, loop
        closures made and rejected, BA rejected, pose-guard rejections, ...); {} when it keeps
        none. Read by the main thread while tracking runs: values may lag by a frame."""
        ...
