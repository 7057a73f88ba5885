"""``visadapt servo``: a law on a real arm, from the command line (docs/on_robot.md).

    visadapt servo --driver franky --host 172.16.0.2 --camera 0 \\
        --marker aruco:4x4_50:7:0.04 --camera-eye 1.2 0.3 0.9 --camera-target 0.4 0 0.3 \\
        --fx 600 --law kinematic --step 30 -20 --duration 20 --out runs/cell [--dry-run]

The arm (``--urdf``, default the built-in ``fr3``) carries the marker on its tool frame; the
camera guess (pose in the robot's base frame, focal length, image size, distortion) seeds
the estimates; the target is the start image moved by ``--step`` [px]. ``--dry-run`` does
everything but send: it connects, reads the arm, tracks the marker, runs the law and the
supervisor, and saves the log. The result is saved as a simulation's (summary.json,
result.npz), whatever ends the run.
"""

from __future__ import annotations

import contextlib
import os
import sys

import numpy as np

from ..errors import InputError
from .args import POSITIVE

DRIVERS = ("franky",)
LAWS = ("kinematic", "inverse-jacobian", "transpose-jacobian")


def add_parser(subparsers) -> None:
    """Add the ``servo`` subcommand."""
    p = subparsers.add_parser("servo", help="run a law on a real arm: a driver, a live camera, "
                              "a marker (--dry-run: everything but sending)")
    p.add_argument("--driver", choices=DRIVERS, required=True,
                   help="the robot's driver (franky: Franka FR3 / Panda, the 'franka' extra)")
    p.add_argument("--host", required=True, help="the robot's address (FCI IP)")
    p.add_argument("--mode", choices=("torque", "velocity"), default=None,
                   help="the driver's command kind (default: the law's)")
    p.add_argument("--urdf", default="fr3", help="the arm: a URDF path or a built-in name")
    p.add_argument("--ee-frame", default=None, help="the frame carrying the marker")
    p.add_argument("--camera", required=True,
                   help="a device index (0), a video file or a stream URL")
    p.add_argument("--camera-latency", type=float, default=0.0, metavar="S",
                   help="the camera's capture latency [s], subtracted from each frame's stamp")
    p.add_argument("--marker", required=True, metavar="aruco:DICT:ID:SIDE",
                   help="the marker: family (aruco or apriltag), dictionary, id, side [m], "
                        "e.g. aruco:4x4_50:7:0.04 or apriltag:36h11:0:0.05")
    p.add_argument("--points", choices=("centre", "corners"), default="centre",
                   help="the features: the marker's centre, or its 4 corners")
    p.add_argument("--camera-eye", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"),
                   help="the camera guess: its position in the robot's base frame [m]")
    p.add_argument("--camera-target", type=float, nargs=3, required=True,
                   metavar=("X", "Y", "Z"), help="a point the camera guess looks at [m]")
    p.add_argument("--fx", type=POSITIVE, default=600.0, help="the focal length guess [px]")
    p.add_argument("--image", type=int, nargs=2, default=(640, 480), metavar=("W", "H"),
                   help="the image size [px]")
    p.add_argument("--dist", type=float, nargs="*", default=None, metavar="K",
                   help="OpenCV distortion coefficients of the camera guess (k1 k2 p1 p2 k3)")
    p.add_argument("--law", choices=LAWS, default="kinematic",
                   help="the law: kinematic (joint velocities) or a torque law")
    p.add_argument("--step", type=float, nargs=2, default=(30.0, -20.0), metavar=("DU", "DV"),
                   help="the target: the start image moved by this [px]")
    p.add_argument("--duration", type=POSITIVE, default=20.0, help="run time [s], robot clock")
    p.add_argument("--dry-run", action="store_true",
                   help="everything but sending: no motion is started")
    p.add_argument("--out", default=None, help="save the result into this folder")
    p.add_argument("--meshcat", action="store_true",
                   help="a live Meshcat view of the arm and the image points (10 Hz, drawn in "
                        "another process: the control loop never waits for it)")
    p.add_argument("--meshcat-host", default="127.0.0.1",
                   help="the address the Meshcat web server listens on (default: this machine)")
    p.set_defaults(func=cmd_servo)


def parse_marker(text: str) -> tuple[str, int, float]:
    """``(dictionary, id, side [m])`` of ``aruco:4x4_50:7:0.04`` / ``apriltag:36h11:0:0.05``."""
    parts = text.split(":")
    if len(parts) != 4 or parts[0] not in ("aruco", "apriltag"):
        raise InputError(f"--marker {text!r}: expected FAMILY:DICT:ID:SIDE with FAMILY aruco or "
                         "apriltag, e.g. aruco:4x4_50:7:0.04")
    try:
        marker_id, side = int(parts[2]), float(parts[3])
    except ValueError:
        raise InputError(f"--marker {text!r}: the id is an integer, the side a length [m]"
                         ) from None
    if not (side > 0 and marker_id >= 0):
        raise InputError(f"--marker {text!r}: id >= 0 and side > 0 [m]")
    dictionary = parts[1] if parts[0] == "aruco" else f"apriltag_{parts[1]}"
    return dictionary, marker_id, side


def marker_features(points: str, side: float) -> list[list[float]]:
    """The feature offsets in the tool frame [m]: the centre, or the corners in the
    detector's order with the tag's columns along the tool's x and its rows along y."""
    if points == "centre":
        return [[0.0, 0.0, 0.0]]
    h = side / 2
    return [[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]]


def cmd_servo(args) -> int:
    """Connect, track, run the law under the supervisor, save; exit 0 when it converged."""
    from ..camera.pinhole import PinholeCamera
    from ..servo import ServoLoop
    from ..servo.run import drive
    from ..vision.capture import ClockMap, MarkerTracker, VideoSource
    from ..vision.detect import MarkerDetector
    from .outcome import status_code
    from .run import load_robot_checked

    dictionary, marker_id, side = parse_marker(args.marker)
    out = args.out
    robot_kw = dict(ee_frame=args.ee_frame, features=marker_features(args.points, side))
    robot = load_robot_checked(args.urdf, **robot_kw)
    w, h = args.image
    guess = PinholeCamera.look_at(eye=args.camera_eye, target=args.camera_target, fx=args.fx,
                                  width=w, height=h)
    K = np.array([[guess.fx, 0.0, guess.u0], [0.0, guess.fy, guess.v0], [0.0, 0.0, 1.0]])
    detector = MarkerDetector(dictionary, camera_matrix=K if args.dist else None,
                              dist_coeffs=args.dist or None)
    camera = _camera(args.camera)  # (what can be checked, before the robot is touched)
    kind = args.mode or ("velocity" if args.law == "kinematic" else "torque")
    clock = ClockMap()
    with contextlib.ExitStack() as stack:  # (the view closes, the arm stops, however it ends)
        view = stack.enter_context(_live_view(args, robot_kw, guess)) if args.meshcat else None
        driver = stack.enter_context(_driver(args, kind))  # (a refused set-up stops it too)
        source = stack.enter_context(VideoSource(
            camera, latency=args.camera_latency,
            realtime=isinstance(camera, str) and os.path.isfile(camera)))
        tracker = MarkerTracker(source, detector, marker_id, points=args.points, clock=clock)
        x0 = _first_image(driver, tracker, clock)
        servo = ServoLoop(robot, guess, args.law, target=x0 + np.tile(args.step, len(x0) // 2),
                          driver=driver)
        on_tick = None
        if view is not None:
            def on_tick(out, t, q):  # (one comparison a tick; the copy at the view's rate)
                if t >= view.due:
                    view.offer(t, servo.configuration(q), out.x, out.x_task)
        try:
            drive(servo, driver, tracker, args.duration, send=not args.dry_run, clock=clock,
                  on_tick=on_tick)
        finally:
            if out is not None and servo.log is not None and servo.log.rows:
                servo.save(out)
    status = servo.status
    c = servo.counters()
    print(f"visadapt servo: {args.law} on {driver.name}{' (dry run)' if args.dry_run else ''}: "
          f"{status}; {c['updates']} updates, {c['frames']} frames, "
          f"{c.get('outlier_frames', 0)} outliers" + (f"; saved in {out}" if out else "")
          + (f"; Meshcat drew {view.drawn} of {view.offered} states" if view is not None else ""))
    if args.dry_run:  # nothing moved: "not converged" is expected, a stop is not
        return 4 if servo.safety.stopped else 0
    return status_code(status)


def _live_view(args, robot_kw, guess):
    """The ``--meshcat`` view (started before the arm is touched; its URL printed)."""
    from ..viz.live import LiveView

    view = LiveView((args.urdf, robot_kw), guess, host=args.meshcat_host)
    print(f"visadapt servo: Meshcat view at {view.url} (the camera drawn is the guess)",
          flush=True)
    return view


def _driver(args, kind: str):
    from ..drivers.franky import FrankyDriver

    return FrankyDriver(args.host, kind)


def _camera(text: str):
    """A device index as an int, else the path or URL as given."""
    if text.isdigit():
        return int(text)
    if "://" not in text and not os.path.exists(text):
        raise InputError(f"--camera {text!r}: not a device index, an existing video file or a "
                         "stream URL")
    return text


def _first_image(driver, tracker, clock) -> np.ndarray:
    """The marker's image at the start (the target is relative to it); the driver's clock
    and the camera's paired once."""
    t, _, _ = driver.read()
    clock.add(t)
    x, _ = tracker.wait()
    sys.stdout.flush()
    return np.asarray(x, dtype=float)
