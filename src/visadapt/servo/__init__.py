"""The adaptive laws on the user's own robot: a servo loop for their control loop.

Example (a simulated arm stands in for the driver; see docs/servo.md)::

    from visadapt.servo import ServoLoop
    servo = ServoLoop(robot, nominal_camera, "kinematic", target=x_goal, control_period=0.002)
    servo.start(q, x, t=now)
    while running:
        out = servo.update(now, q, dq, x_new_frame_or_None)
        send(out.command)
    servo.save("out/my_run")      # summary.json + result.npz, as a simulation
"""

from .build import LawSetup, command_limits
from .joints import JointMap
from .loop import ServoCommand, ServoLoop
from .measurement import FrameTracker
from .run import run_servo

__all__ = ["ServoLoop", "ServoCommand", "LawSetup", "JointMap", "FrameTracker", "run_servo",
           "command_limits"]
