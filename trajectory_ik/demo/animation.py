"""An animated picture of a recorded run: the arm, the reference path and the hand's trace.

    python -m trajectory_ik.demo.animation RECORDING OUTPUT.gif [--fps N] [--robot NAME]

Rendered after the run from its recording (:class:`.recording.RecordedRun`), headless, by
PyBullet's software renderer (:class:`trajectory_ik.sim.rendering.ArmRenderer`): a frame
every ``1/fps`` s of the loop's own time, so it plays at the speed the arm moved. Over each
frame, the reference path of every controller in the recording (``.../reference_path``) as a
grey line and the measured hand (``.../executed_path``) so far as a blue trace, both fainter
where the arm is in front of them. A run is cut into :class:`Segment` s (one per trajectory,
captioned; the pauses between them are left out). Animated GIF, made with Pillow.

A new demo gets its own animation by adding its robot's camera to :data:`CAMERAS` (under the
name its ``--robot`` option uses) and passing its segments; a dual-arm recording's two
controllers (namespaced paths) are both drawn with no change here.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
import math
import sys
from typing import Dict, List, Optional, Sequence

import numpy as np

from trajectory_ik.demo.quiet import quiet_c_output
from trajectory_ik.demo.recording import RecordedRun

with quiet_c_output():   # PyBullet prints its build banner when it is first imported
    from trajectory_ik.sim.rendering import ArmRenderer
    from trajectory_ik.sim.rendering import CameraView

#: The camera of each robot's demo animation, by the name of the demo's robot.
CAMERAS: Dict[str, CameraView] = {
    # From the front right and above: the paths (in the y-z plane, on the -y side of the
    # hand) are seen nearly face-on, the arm beside them rather than in front.
    'arm7': CameraView(target=(0.38, -0.08, 0.48), distance=1.2, yaw=50.0, pitch=-15.0),
}
DEFAULT_FPS = 12.5
REFERENCE_RGB = (110, 110, 110)
TRACE_RGB = (20, 90, 220)
HIDDEN_ALPHA = 70            # of a path where the arm is in front of it (of 255)
OCCLUSION_MARGIN_M = 0.02    # a path this much behind the drawn surface counts as hidden
CAPTION_RGB = (40, 40, 40)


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


def render_frame(renderer, run: RecordedRun, segment: Segment, t: float, font):
    """One frame: the arm at ``t``, every reference path of the segment, the traces so far."""
    from PIL import Image
    from PIL import ImageDraw

    renderer.pose(run.joints_at(t))
    rgb, depth = renderer.render()
    picture = Image.fromarray(rgb).convert('RGBA')
    layer = Image.new('RGBA', picture.size, (0, 0, 0, 0))
    for topic in sorted(run.paths):
        if topic.endswith('reference_path'):
            _draw_polyline(layer, renderer, depth,
                           run.path_between(topic, segment.start, segment.end),
                           REFERENCE_RGB, 2)
    for topic in sorted(run.paths):
        if topic.endswith('executed_path'):
            _draw_polyline(layer, renderer, depth, run.path_between(topic, segment.start, t),
                           TRACE_RGB, 3)
    picture = Image.alpha_composite(picture, layer)
    draw = ImageDraw.Draw(picture)
    draw.text((10, 8), f'{segment.label}   t = {t - segment.start:4.1f} s',
              fill=CAPTION_RGB + (255,), font=font)
    bottom = picture.height - 14
    for left, rgb, text in ((10, REFERENCE_RGB, 'reference'), (110, TRACE_RGB, 'hand')):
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

    from trajectory_ik.core.robot_model import RobotModel

    run = RecordedRun.read(recording)
    if segments is None:
        segments = [Segment('', float(run.joint_times[0]), float(run.joint_times[-1]))]
    font = ImageFont.load_default(size=15)
    with quiet_c_output():   # PyBullet's warnings while it loads (links without inertia)
        renderer = ArmRenderer(RobotModel(run.urdf_xml), camera)
    with renderer:
        frames = [render_frame(renderer, run, segment, t, font)
                  for segment, t in frame_times(segments, fps)]
    write_gif(frames, output, fps)
    return len(frames)


def main(argv=None) -> int:
    """``python -m trajectory_ik.demo.animation RECORDING OUTPUT.gif``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('recording', help='a rosbag2 MCAP recording (file or bag directory)')
    parser.add_argument('output', help='the animated GIF to write')
    parser.add_argument('--fps', type=float, default=DEFAULT_FPS, help='frames per second')
    parser.add_argument('--robot', default='arm7', choices=sorted(CAMERAS),
                        help='whose demo camera to use')
    args = parser.parse_args(argv)
    frames = animate(args.recording, args.output, camera=CAMERAS[args.robot], fps=args.fps)
    print(f'{frames} frames written to {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
