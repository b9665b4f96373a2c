"""`lwcpl simulate --video sim.mp4|sim.gif`: the replay rendered on the CPU, no display needed.

After the run, the recorded joint positions are replayed frame by frame in a fresh PyBullet
DIRECT client with the same robot, sponge and surface, and rendered by PyBullet's TINY
renderer (``getCameraImage``). The tool path so far (25 points a second of contact, 1 mm
above the surface) is drawn over each frame where the depth buffer shows nothing in front of
it, and a line of text gives the time, the normal force and the alignment error. The camera looks at the circle centre from 50° above the surface and
110° round from the base-to-centre direction (beside the arm, which hides the pad from
behind and from above), with the surface normal up.

MP4 (H.264) is written by imageio-ffmpeg, which ships its own ffmpeg binary: the optional
extra ``video`` (``pip install 'lwcpl[video]'``); GIF by Pillow (installed with matplotlib),
frames quantised by its fast octree. The file appears atomically, like every lwcpl output.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.errors import UsageError
from lwcpl_cli.outputs import atomic_path, check_output
from lwcpl_cli.sim.metrics import alignment_error_deg
from lwcpl_cli.sim.world import World

if TYPE_CHECKING:
    from lwcpl_cli.robots import Robot
    from lwcpl_cli.sim.run import SimulationResult
    from lwcpl_cli.sim.surfaces import Surface

Array = NDArray[np.float64]
SUFFIXES = (".mp4", ".gif")
INSTALL_HINT = "pip install 'lwcpl[video]'"
SURFACE_RGBA = (0.62, 0.70, 0.80, 1.0)
TRAIL_RGBA = (1.0, 0.45, 0.0, 1.0)
CAMERA_ELEVATION, CAMERA_AZIMUTH = 50.0, 110.0  # degrees above the surface, from the base-to-target direction
TRAIL_HZ = 25.0  # points a second of the drawn tool path, whatever the frame rate


@dataclass(frozen=True)
class VideoOptions:
    """Frame rate (frames per simulated second), frame size in pixels, camera distance (m)."""

    fps: float = 15.0
    width: int = 320
    height: int = 240
    distance: float = 0.75
    trail: bool = True
    caption: bool = True

    def check(self) -> None:
        if not (np.isfinite(self.fps) and 1.0 <= self.fps <= 60.0):
            raise UsageError(f"expected --video-fps in [1, 60], got {self.fps:g}")
        for name, v in (("width", self.width), ("height", self.height)):
            if not (64 <= v <= 1920) or v % 2:
                raise UsageError(f"expected an even video {name} in [64, 1920] pixels, got {v}")


def parse_size(text: str) -> tuple[int, int]:
    """``"320x240"`` as (width, height); a UsageError otherwise."""
    w, sep, h = text.lower().partition("x")
    try:
        size = (int(w), int(h))
    except ValueError:
        size = (0, 0)
    if not sep or min(size) <= 0:
        raise UsageError(f"--video-size expects WIDTHxHEIGHT like 320x240, got {text!r}")
    return size


def _missing(suffix: str) -> list[str]:
    need = {".mp4": ("imageio_ffmpeg", "imageio-ffmpeg"), ".gif": ("PIL", "Pillow")}[suffix]
    return [] if importlib.util.find_spec(need[0]) is not None else [need[1]]


def video_available(suffix: str) -> bool:
    """Whether the packages that write ``suffix`` (.mp4 or .gif) are installed."""
    return not _missing(suffix.lower())


def check_video(path: str | os.PathLike[str], opts: VideoOptions | None = None) -> None:
    """Refuse, before any simulation, a video that cannot be written: suffix, options, imageio."""
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise UsageError(f"--video writes .mp4 or .gif, got {Path(path).name!r}")
    (opts or VideoOptions()).check()
    missing = _missing(suffix)
    if missing:
        raise UsageError(f"--video {suffix[1:].upper()} needs {' and '.join(missing)}, not installed: {INSTALL_HINT}")


def frame_indices(t: Array, fps: float) -> NDArray[np.intp]:
    """The sample shown in each frame: one every 1/fps s from t[0] through t[-1]."""
    n = int(np.floor((t[-1] - t[0]) * fps + 1e-9)) + 1
    ticks = t[0] + np.arange(n) / fps
    return np.clip(np.searchsorted(t, ticks - 1e-9), 0, len(t) - 1)


def camera(surface: Surface, target: Array, distance: float, lift: float = 0.0) -> tuple[Array, Array, Array]:
    """(eye, look-at point, up): looking at ``target`` lifted ``lift`` m off the surface, from
    above the surface and beyond the target as seen from the robot's base; up = the normal."""
    n = surface.normals_at(np.asarray(target, float)[None])[0]
    target = np.asarray(target, float) + lift * n
    away = np.array([target[0], target[1], 0.0])
    away = away - (away @ n) * n
    if np.linalg.norm(away) < 1e-6:
        away = np.array([1.0, 0.0, 0.0]) - n[0] * n
    away /= np.linalg.norm(away)
    side = np.cross(n, away)
    elevation, azimuth = np.radians(CAMERA_ELEVATION), np.radians(CAMERA_AZIMUTH)
    look = np.sin(elevation) * n + np.cos(elevation) * (np.cos(azimuth) * away + np.sin(azimuth) * side)
    return target + distance * look, target, n


NEAR, FAR = 0.02, 5.0  # m, camera clipping planes


def render_frames(robot: Robot, result: SimulationResult, opts: VideoOptions) -> Iterator[NDArray[np.uint8]]:
    """(height, width, 3) RGB frames of ``result`` (a SimulationResult of ``robot``)."""
    target = result.centre if np.all(np.isfinite(result.centre)) else result.surface.apex
    eye, look_at, up = camera(result.surface, target, opts.distance, lift=0.04)
    align = alignment_error_deg(result.rotation, result.position, result.surface)
    trail = frame_indices(result.t, TRAIL_HZ)
    trail = trail[result.contact[trail]]
    # on the surface (1 mm above it), not where the pressed pad puts the tool point
    pts = result.position[trail]
    pts = pts - (result.surface.distance(pts) - 0.001)[:, None] * result.surface.normals_at(pts)
    with World(robot, result.surface, dt=result.config.dt, sponge=result.config.sponge) as world:
        pb, c = world.pb, world.client
        pb.changeVisualShape(world.surface_body, -1, rgbaColor=SURFACE_RGBA, physicsClientId=c)
        view = pb.computeViewMatrix(list(map(float, eye)), list(map(float, look_at)), list(map(float, up)), physicsClientId=c)
        proj = pb.computeProjectionMatrixFOV(45.0, opts.width / opts.height, NEAR, FAR, physicsClientId=c)
        pix, depth = _project(pts, view, proj, opts.width, opts.height)
        for k in frame_indices(result.t, opts.fps):
            world.reset(result.q[k])
            img = pb.getCameraImage(opts.width, opts.height, view, proj, renderer=pb.ER_TINY_RENDERER,
                                    flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=c)
            rgb = np.reshape(np.asarray(img[2], dtype=np.uint8), (opts.height, opts.width, 4))[:, :, :3]
            shown = int(np.searchsorted(trail, k, side="right"))
            if (opts.trail and shown > 1) or opts.caption:
                zbuf = np.reshape(np.asarray(img[3], dtype=float), (opts.height, opts.width))
                caption = f"t {result.t[k]:4.1f} s   f_z {result.wrench[k, 2]:5.2f} N   align {align[k]:4.2f} deg"
                rgb = _overlay(rgb, pix[:shown] if opts.trail else pix[:0], depth[:shown], zbuf,
                               caption if opts.caption else "")
            yield np.ascontiguousarray(rgb)


def _linear_depth(z: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance along the view axis (m) of a depth-buffer value in [0, 1]."""
    return FAR * NEAR / (FAR - (FAR - NEAR) * z)


def _project(points: Array, view: Any, proj: Any, width: int, height: int) -> tuple[Array, Array]:
    """Pixel coordinates (K, 2) and view depth (K,) m of world points, PyBullet's camera matrices."""
    v = np.asarray(view, float).reshape(4, 4).T  # PyBullet's matrices are column-major
    p = np.asarray(proj, float).reshape(4, 4).T
    clip = (p @ v @ np.c_[points, np.ones(len(points))].T).T
    ndc = clip[:, :3] / clip[:, 3:4]
    pix = np.c_[(ndc[:, 0] + 1) / 2 * width, (1 - ndc[:, 1]) / 2 * height]
    return pix, _linear_depth((ndc[:, 2] + 1) / 2)


def _overlay(rgb: NDArray[np.uint8], pix: Array, depth: Array, zbuf: Array, caption: str) -> NDArray[np.uint8]:
    """Draw the tool path where nothing hides it (depth test, 5 mm) and the caption line."""
    from PIL import Image, ImageDraw

    im = Image.fromarray(rgb)
    draw = ImageDraw.Draw(im)
    if len(pix) > 1:
        h, w = zbuf.shape
        ij = np.round(pix).astype(int)
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
        seen = np.zeros(len(pix), dtype=bool)
        seen[inside] = depth[inside] <= _linear_depth(zbuf[ij[inside, 1], ij[inside, 0]]) + 0.005
        colour = tuple(int(255 * c) for c in TRAIL_RGBA[:3])
        for a in np.flatnonzero(seen[:-1] & seen[1:]):
            draw.line([tuple(pix[a]), tuple(pix[a + 1])], fill=colour, width=2)
    if caption:
        draw.rectangle((0, 0, im.width, 14), fill=(255, 255, 255))
        draw.text((4, 2), caption, fill=(20, 20, 20))
    return np.asarray(im)


def write_video(
    path: str | os.PathLike[str], result: SimulationResult, robot: Robot, opts: VideoOptions | None = None, *, force: bool = False
) -> Path:
    """Render ``result`` and write it as MP4 (H.264) or GIF at ``path``; returns the path."""
    opts = opts or VideoOptions()
    check_video(path, opts)
    out = check_output(path, force)
    frames = render_frames(robot, result, opts)
    with atomic_path(out, force) as tmp:
        if out.suffix.lower() == ".mp4":
            _write_mp4(tmp, frames, opts)
        else:
            _write_gif(tmp, frames, opts)
    return out


def _write_mp4(tmp: Path, frames: Iterator[NDArray[np.uint8]], opts: VideoOptions) -> None:
    import imageio_ffmpeg

    writer = imageio_ffmpeg.write_frames(
        str(tmp), (opts.width, opts.height), fps=opts.fps, codec="libx264", quality=7, macro_block_size=2,
        ffmpeg_log_level="error", output_params=["-f", "mp4"],  # the temporary name has no .mp4 to go by
    )
    writer.send(None)
    try:
        for frame in frames:
            writer.send(frame)
    finally:
        writer.close()


def _write_gif(tmp: Path, frames: Iterator[NDArray[np.uint8]], opts: VideoOptions) -> None:
    from PIL import Image

    # Pillow's own RGB → palette conversion took 0.65 s for 64 frames of 240×180, the fast
    # octree quantiser 0.10 s, and the file is half the size
    quantised = (Image.fromarray(f).quantize(colors=256, method=Image.Quantize.FASTOCTREE) for f in frames)
    first = next(quantised)
    first.save(tmp, format="GIF", save_all=True, append_images=quantised, duration=int(round(1000.0 / opts.fps)),
               loop=0, optimize=False)
