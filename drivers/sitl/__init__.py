"""ArduPilot SITL bridge: our physics, terrain and camera drive real ArduPilot (JSON backend).

- :mod:`protocol`: servo packets in, JSON state out (byte-exact, SIM_JSON.cpp);
- :mod:`lockstep`: frame_count bookkeeping (step, resend, restart);
- :mod:`mixer`: quad-X PWM → thrust and torque, ArduPilot's thrust curve inverted;
- :mod:`physics`: the built-in simulator's world driven by the mixer;
- :mod:`bridge`: the UDP server (lock-step replies, MJPEG camera);
- :mod:`pacing`: simulated time kept on the wall clock;
- :mod:`serve` / :mod:`remote`: the bridge as a child process, and the parent's handle on it;
- :mod:`process`: launching ``arducopter`` and always stopping it;
- :mod:`stack`: both together, for ``groundstation sitl``.
"""
