"""Choose MuJoCo's OpenGL platform before ``mujoco`` is imported.

MuJoCo reads ``MUJOCO_GL`` once, when the package is imported, so every module of
:mod:`hs_robot.sim` imports this one first. The choice, in order:

1. ``MUJOCO_GL`` already set by the user: respected as it is.
2. ``egl`` when an EGL device display can be initialised (headless Mesa or a GPU driver); the
   probe uses ``ctypes`` only, so neither PyOpenGL nor MuJoCo is loaded to make it.
3. ``osmesa`` when the OSMesa library is installed (Debian: ``libosmesa6``).
4. Nothing, when a display exists: MuJoCo then uses GLFW.

With none of these, simulation still works and only rendering fails, with the message of
:func:`require_offscreen`.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import sys
from dataclasses import dataclass

from hs_robot.errors import BackendError

log = logging.getLogger(__name__)

_EGL_PLATFORM_DEVICE_EXT = 0x313F
_EGL_TRUE = 1


@dataclass(frozen=True)
class GlChoice:
    """The OpenGL platform chosen for offscreen rendering.

    Attributes:
        platform: the ``MUJOCO_GL`` value in force ("egl", "osmesa", "glfw", ...), or None when
            no platform is usable.
        reason: why it was chosen, or why nothing was (for the error message).
    """

    platform: str | None
    reason: str


def has_display() -> bool:
    """True when an X11 or Wayland display is named in the environment."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def probe_egl() -> str | None:
    """Try to initialise an EGL device display the way MuJoCo does; None on success, else why."""
    name = ctypes.util.find_library("EGL") or "libEGL.so.1"
    try:
        lib = ctypes.CDLL(name)
    except OSError as exc:
        return f"libEGL not loadable ({exc})"
    get_proc = lib.eglGetProcAddress
    get_proc.restype = ctypes.c_void_p
    get_proc.argtypes = [ctypes.c_char_p]
    q_addr = get_proc(b"eglQueryDevicesEXT")
    d_addr = get_proc(b"eglGetPlatformDisplayEXT")
    if not q_addr or not d_addr:
        return "EGL lacks the device-platform extensions"
    query = ctypes.CFUNCTYPE(
        ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p), ctypes.POINTER(ctypes.c_int)
    )(q_addr)
    get_display = ctypes.CFUNCTYPE(
        ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p
    )(d_addr)
    initialize = lib.eglInitialize
    initialize.restype = ctypes.c_uint
    initialize.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    devices = (ctypes.c_void_p * 16)()
    count = ctypes.c_int(0)
    if query(16, devices, ctypes.byref(count)) != _EGL_TRUE or count.value < 1:
        return "no EGL device found"
    for i in range(count.value):
        display = get_display(_EGL_PLATFORM_DEVICE_EXT, devices[i], None)
        # No eglTerminate: a device's display is one shared object, and terminating it would
        # pull it from under a MuJoCo renderer that already initialised it (initialising twice
        # is harmless).
        if display and initialize(display, None, None) == _EGL_TRUE:
            return None
    return f"none of {count.value} EGL devices could be initialised"


def probe_osmesa() -> str | None:
    """None when the OSMesa library can be loaded, else why not."""
    name = ctypes.util.find_library("OSMesa") or "libOSMesa.so.8"
    try:
        ctypes.CDLL(name)
    except OSError:
        return "libOSMesa not installed (Debian/Ubuntu: apt install libosmesa6)"
    return None


def choose() -> GlChoice:
    """Decide ``MUJOCO_GL`` and set it in the environment (does not import MuJoCo)."""
    current = os.environ.get("MUJOCO_GL", "").strip().lower()
    if current:
        return GlChoice(current, "MUJOCO_GL set by the environment")
    if "mujoco" in sys.modules:
        # Too late to choose: MuJoCo has read the (empty) variable and uses GLFW.
        return GlChoice("glfw" if has_display() else None,
                        "mujoco was imported before hs_robot.sim could set MUJOCO_GL, so it uses "
                        "GLFW, which needs a display (import hs_robot.sim first, or set "
                        "MUJOCO_GL=egl)")
    egl_problem = probe_egl()
    if egl_problem is None:
        os.environ["MUJOCO_GL"] = "egl"
        return GlChoice("egl", "EGL device display available")
    osmesa_problem = probe_osmesa()
    if osmesa_problem is None:
        os.environ["MUJOCO_GL"] = "osmesa"
        return GlChoice("osmesa", f"EGL unusable ({egl_problem}); OSMesa found")
    if has_display():
        return GlChoice("glfw", f"EGL unusable ({egl_problem}); using the display through GLFW")
    return GlChoice(None, f"EGL unusable: {egl_problem}; OSMesa unusable: {osmesa_problem}; "
                          "no display")


CHOICE: GlChoice = choose()
log.debug("MuJoCo GL platform: %s (%s)", CHOICE.platform, CHOICE.reason)


def require_offscreen() -> str:
    """The platform for offscreen rendering; raises BackendError when there is none."""
    if CHOICE.platform is None:
        raise BackendError(
            "no OpenGL platform for offscreen rendering: "
            f"{CHOICE.reason}. Install EGL (libegl1) or OSMesa (libosmesa6), or set MUJOCO_GL."
        )
    return CHOICE.platform
