"""An animated picture of a recorded run: the arm, the reference path and the hand's trace.

    python -m trajectory_ik.demo.animation RECORDING OUTPUT.gif [--fps N] [--robot NAME]

Rendered after the run from its recording (:class:`.recording.RecordedRun`), headless, by
PyBullet's software renderer (:class:`trajectory_ik.sim.rendering.ArmRenderer`): a frame
every ``1/fps`` s of the loop's own time, so it plays at the speed the arm moved. Over each
frame, the reference path of every controller in the recording (``.../reference_path``) as a
grey line and the measured hand (``.../executed_path``) so far as a blue trace, both fainter
where the arm is in front of them; the paths are drawn in their own frame (a torso's, say) as
the robot is posed. A push on the robot (``arm_sim/external_wrench``) is a red arrow onto the
link while it lasts. A run is cut into :class:`Segment` s (one per trajectory, captioned; the
pauses between them are left out). Animated GIF, made with Pillow.

A new demo gets its own animation by adding its robot's camera to :data:`CAMERAS` (under the
name its ``--robot`` option uses) and passing its segments; a dual-arm recording's two
controllers (renamed, ``left_ik/...`` and ``right_ik/...``) are both drawn with no change here.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import math
import os
import sys
import time
from typing import Dict, List, Optional, Sequence

import numpy as np

from trajectory_ik.core.c_output import captured_c_output
from trajectory_ik.demo.recording import RecordedRun

with captured_c_output():   # PyBullet prints its build banner when it is first imported
    from trajectory_ik.sim import ArmRenderer
    from trajectory_ik.sim import CameraView
    from trajectory_ik.sim.pybullet_loading import se3_of

#: The camera of each robot's demo animation, by the name of the demo's robot.
CAMERAS: Dict[str, CameraView] = {
    # From the front right and above: the paths (in the y-z plane, on the -y side of the
    # hand) are seen nearly face-on, the arm beside them rather than in front.
    'arm7': CameraView(target=(0.38, -0.08, 0.48), distance=1.2, yaw=50.0, pitch=-15.0),
    # From the front, a little to the robot's right: both hands and their paths in view.
    'dual_arm': CameraView(target=(0.3, 0.0, 1.25), distance=2.0, yaw=105.0, pitch=-10.0),
}
DEFAULT_FPS = 12.5
REFERENCE_RGB = (110, 110, 110)
TRACE_RGB = (20, 90, 220)
HIDDEN_ALPHA = 70            # of a path where the arm is in front of it (of 255)
OCCLUSION_MARGIN_M = 0.02    # a path this much behind the drawn surface counts as hidden
CAPTION_RGB = (40, 40, 40)
PUSH_RGB = (215, 30, 30)
PUSH_ARROW_M_PER_N = 0.025   # the arrow's length in the scene per newton of push


@dataclass(frozen=True)
class Segment:
    """A stretch of a run to animate, in the loop's own time.

    Attributes:
        label: the caption ("circle").
        start, end: [s], stamps of the recording's messages.
    """

    label: str
    start: float
    end: float


def frame_times(segments: Sequence[Segment], fps: float) -> List[tuple]:
    """(segment, t) for every frame: each segment from its start to its end, 1/fps apart."""
    frames = []
    for segment in segments:
        count = max(int(math.floor((segment.end - segment.start) * fps)), 0) + 1
        frames += [(segment, segment.start + k / fps) for k in range(count)]
    return frames


def _draw_polyline(layer, renderer, depth: np.ndarray, points: np.ndarray, rgb, width: int):
    """Draw a 3-D polyline over the picture, faint where the arm hides it."""
    from PIL import ImageDraw

    if len(points) < 2:
        return
    draw = ImageDraw.Draw(layer)
    pixels, distances = renderer.project(points)
    height, width_px = depth.shape
    for k in range(len(points) - 1):
        (u0, v0), (u1, v1) = pixels[k], pixels[k + 1]
        u, v = int((u0 + u1) / 2), int((v0 + v1) / 2)
        hidden = (0 <= u < width_px and 0 <= v < height and 0.5 * (distances[k] + distances[k + 1])
                  > depth[v, u] + OCCLUSION_MARGIN_M)
        draw.line([(u0, v0), (u1, v1)], fill=rgb + ((HIDDEN_ALPHA if hidden else 255),),
                  width=width)


def in_world(renderer, frame: str, points: np.ndarray) -> np.ndarray:
    """Points (K, 3) [m] given in the link ``frame`` ('' : the world), in the world as posed."""
    if not frame or not len(points):
        return points
    placement = se3_of(*renderer.link_pose(frame))
    return points @ placement.rotation.T + placement.translation


def _draw_push(draw, renderer, run: RecordedRun, t: float, font) -> None:
    """The push in force at ``t``: a red arrow onto the pushed link, labelled."""
    push = run.push_at(t)
    if push is None:
        return
    link, force = push
    head = np.array(renderer.link_pose(link or renderer.tip_frame)[0])
    (tail_px, head_px), _ = renderer.project([head - PUSH_ARROW_M_PER_N * force, head])
    along = head_px - tail_px
    along = along / max(np.linalg.norm(along), 1e-9)
    side = np.array([-along[1], along[0]])
    draw.line([tuple(tail_px), tuple(head_px - 6 * along)], fill=PUSH_RGB + (255,), width=4)
    draw.polygon([tuple(head_px), tuple(head_px - 12 * along + 6 * side),
                  tuple(head_px - 12 * along - 6 * side)], fill=PUSH_RGB + (255,))
    draw.text(tuple(tail_px + (-20, 6)), f'push {np.linalg.norm(force):.0f} N',
              fill=PUSH_RGB + (255,), font=font)


def render_frame(renderer, run: RecordedRun, segment: Segment, t: float, font):
    """One frame: the arm at ``t``, every reference path of the segment, the traces so far."""
    from PIL import Image
    from PIL import ImageDraw

    renderer.pose(run.joints_at(t))
    rgb, depth = renderer.render()
    picture = Image.fromarray(rgb).convert('RGBA')
    layer = Image.new('RGBA', picture.size, (0, 0, 0, 0))
    for suffix, until, rgb, width in (('reference_path', segment.end, REFERENCE_RGB, 2),
                                      ('executed_path', t, TRACE_RGB, 3)):
        for topic in sorted(name for name in run.paths if name.endswith(suffix)):
            points = run.path_between(topic, segment.start, until)
            _draw_polyline(layer, renderer, depth,
                           in_world(renderer, run.path_frames.get(topic, ''), points), rgb,
                           width)
    picture = Image.alpha_composite(picture, layer)
    draw = ImageDraw.Draw(picture)
    _draw_push(draw, renderer, run, t, font)
    draw.text((10, 8), f'{segment.label}   t = {t - segment.start:4.1f} s',
              fill=CAPTION_RGB + (255,), font=font)
    bottom = picture.height - 14
    legend = ((10, REFERENCE_RGB, 'reference'), (110, TRACE_RGB, 'hand'))
    for left, rgb, text in legend + (((180, PUSH_RGB, 'push'),) if run.pushes else ()):
        draw.line([(left, bottom), (left + 22, bottom)], fill=rgb + (255,), width=3)
        draw.text((left + 28, bottom - 9), text, fill=CAPTION_RGB + (255,), font=font)
    return picture.convert('RGB')


def write_gif(frames: list, path: str, fps: float) -> None:
    """An endlessly looping GIF with one palette for all frames (steady colours, smaller).

    The palette is made from a strip of frames spread over the run, so the traces' colours,
    which grow through it, are in it.
    """
    from PIL import Image

    picks = [frames[k] for k in np.linspace(0, len(frames) - 1, min(len(frames), 8)).astype(int)]
    strip = Image.new('RGB', (picks[0].width * len(picks), picks[0].height))
    for k, frame in enumerate(picks):
        strip.paste(frame, (k * frame.width, 0))
    palette = strip.quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    indexed = [frame.quantize(palette=palette, dither=Image.Dither.NONE) for frame in frames]
    indexed[0].save(path, save_all=True, append_images=indexed[1:], loop=0,
                    duration=int(round(1000.0 / fps)), optimize=True, disposal=1)


def animate(recording: str, output: str, *, segments: Optional[Sequence[Segment]] = None,
            camera: CameraView = CAMERAS['arm7'], fps: float = DEFAULT_FPS) -> int:
    """Render a recording's run into an animated GIF; return the number of frames.

    Args:
        recording: a rosbag2 MCAP recording with the robot, joint states and paths.
        output: the GIF to write.
        segments: the stretches to animate; default: the whole recording, uncaptioned.
        camera: the view.
        fps: frames per second of the loop's time (and of playback).

    Raises:
        RecordingError: if the recording cannot be read or lacks what is drawn.
        SimulationError: if the robot cannot be loaded for rendering.
    """
    from PIL import ImageFont

    from trajectory_ik.core import RobotModel

    run = RecordedRun.read(recording)
    if segments is None:
        segments = [Segment('', float(run.joint_times[0]), float(run.joint_times[-1]))]
    font = ImageFont.load_default(size=15)
    with captured_c_output():   # PyBullet's warnings while it loads (links without inertia)
        renderer = ArmRenderer(RobotModel(run.urdf_xml), camera)
    with renderer:
        frames = [render_frame(renderer, run, segment, t, font)
                  for segment, t in frame_times(segments, fps)]
    write_gif(frames, output, fps)
    return len(frames)


def write_animation(recording: str, output: str, segments: Optional[Sequence[Segment]] = None,
                    robot: str = 'arm7', fps: float = DEFAULT_FPS) -> None:
    """:func:`animate` with ``robot``'s demo camera, and say what was written."""
    started = time.monotonic()
    frames = animate(recording, output, segments=segments, camera=CAMERAS[robot], fps=fps)
    print(f'animation written to {output} ({frames} frames, '
          f'{os.path.getsize(output) / 1e6:.1f} MB, rendered in '
          f'{time.monotonic() - started:.1f} s)')


def main(argv=None) -> int:
    """``python -m trajectory_ik.demo.animation RECORDING OUTPUT.gif``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('recording', help='a rosbag2 MCAP recording (file or bag directory)')
    parser.add_argument('output', help='the animated GIF to write')
    parser.add_argument('--fps', type=float, default=DEFAULT_FPS, help='frames per second')
    parser.add_argument('--robot', default='arm7', choices=sorted(CAMERAS),
                        help='whose demo camera to use')
    args = parser.parse_args(argv)
    write_animation(args.recording, args.output, robot=args.robot, fps=args.fps)
    return 0


if __name__ == '__main__':
    sys.exit(main())
