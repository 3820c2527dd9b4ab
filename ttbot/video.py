"""`ttbot trials --video FILE.mp4`: trials rendered from the broadcast camera, encoded with OpenCV."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ttbot.errors import ConfigError
from ttbot.trial_stats import summarize
from ttbot.trials import TrialsConfig, TrialsResult, incoming_balls, run_chunk

FPS = 50  # the sim triggers at 200 Hz: the video plays at a quarter of real speed


def record_video(config: TrialsConfig, path: str | Path, width: int = 960, height: int = 720) -> TrialsResult:
    """Play `config.n` trials in this process, write each trigger's broadcast view to `path`, and return
    the trials' result."""
    import cv2

    from sim.render import offscreen_renderer

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter.fourcc(*"mp4v"), FPS, (width, height))
    if not writer.isOpened():
        raise ConfigError(f"cannot write the video {out} (OpenCV's mp4v encoder)")
    state: dict[str, object] = {}

    def on_frame(world) -> None:  # type: ignore[no-untyped-def]
        if "renderer" not in state:
            state["renderer"] = offscreen_renderer(world.world, width, height)
        renderer = state["renderer"]
        renderer.update_scene(world.world.data, camera="broadcast")  # type: ignore[attr-defined]
        rgb = np.asarray(renderer.render())  # type: ignore[attr-defined]
        frame = np.ascontiguousarray(rgb[:, :, ::-1])
        cv2.putText(
            frame,
            f"t = {world.t:.3f} s  (1/4 speed)",
            (20, 36),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.9,
            (255, 255, 255),
            2,
            cv2.LINE_AA,
        )
        writer.write(frame)

    balls = incoming_balls(config)
    t0 = time.perf_counter()
    try:
        records, messages, play_s = run_chunk(config, list(range(len(balls))), balls, 0, None, on_frame)
        summary = summarize(records, messages, play_s, config)
        summary["wall_s"] = time.perf_counter() - t0
        return TrialsResult(summary=summary, records=records)
    finally:
        writer.release()
        if "renderer" in state:
            state["renderer"].close()  # type: ignore[attr-defined]
