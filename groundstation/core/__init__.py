"""Pure core: frames, spherical camera, window constants, translational flow, control law, theory.

No sockets, threads, files, environment or clock reads; time is passed in. Modules:
``frames``, ``camera``, ``window``, ``flow``, ``control``, ``theory``, ``slope``, ``types``.
"""
