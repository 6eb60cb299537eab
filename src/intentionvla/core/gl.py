"""MuJoCo's OpenGL backend, settled before anything imports mujoco.

mujoco reads MUJOCO_GL once, when it is first imported, and raises (a 26-line traceback
from whatever imported it) on a value it does not know; its EGL and OSMesa backends also
refuse a PYOPENGL_PLATFORM that names another platform. `resolve_gl_backend` runs first
(the console script calls it before building its parser) and:

- MUJOCO_GL unset or empty: picks an offscreen backend (EGL, or OSMesa when only it is
  installed, or the one PYOPENGL_PLATFORM names) and sets PYOPENGL_PLATFORM to match, so a
  headless machine renders; a PYOPENGL_PLATFORM it overrides is said in one `note:` line;
- MUJOCO_GL set: must be a value mujoco accepts (raises `GLSettingError` naming them), and
  an offscreen one must agree with PYOPENGL_PLATFORM (raises naming both otherwise).
"""
from __future__ import annotations

import ctypes.util
import os
from collections.abc import MutableMapping

OFFSCREEN = ("egl", "osmesa")
# What mujoco's gl_context accepts on Linux (case and surrounding spaces ignored).
ACCEPTED = OFFSCREEN + ("glfw", "glx", "enable", "enabled", "on", "true", "1",
                        "disable", "disabled", "off", "false", "0")


class GLSettingError(ValueError):
    """MUJOCO_GL / PYOPENGL_PLATFORM settings that mujoco would fail on."""


def default_offscreen(preferred: str = "") -> str:
    """`preferred` when it is an offscreen backend whose library is installed, else EGL
    (OSMesa when only that is installed)."""
    if preferred == "osmesa" and ctypes.util.find_library("OSMesa"):
        return "osmesa"
    osmesa_only = not ctypes.util.find_library("EGL") and ctypes.util.find_library("OSMesa")
    return "osmesa" if osmesa_only else "egl"


def resolve_gl_backend(environ: MutableMapping[str, str] = os.environ) -> str | None:
    """Settle MUJOCO_GL and PYOPENGL_PLATFORM in `environ` (see the module docstring);
    -> a one-line note when a setting was corrected, else None."""
    chosen = environ.get("MUJOCO_GL", "").strip().lower()
    platform = environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    if not chosen:  # unset or empty: mujoco would fall back to a windowed GLFW context
        backend = default_offscreen(platform)
        environ["MUJOCO_GL"] = environ["PYOPENGL_PLATFORM"] = backend
        if platform and platform != backend:
            return (f"note: PYOPENGL_PLATFORM={platform} does not fit offscreen rendering: using {backend} "
                    f"for MUJOCO_GL and PYOPENGL_PLATFORM (set MUJOCO_GL to choose)")
        return None
    if chosen not in ACCEPTED:
        raise GLSettingError(f"MUJOCO_GL={environ['MUJOCO_GL']!r} is not a MuJoCo rendering backend: use egl or "
                             f"osmesa (offscreen), glfw or glx (a display), or unset it to pick one")
    environ["MUJOCO_GL"] = chosen
    if chosen in OFFSCREEN:
        if platform and platform != chosen:
            raise GLSettingError(f"MUJOCO_GL={chosen} but PYOPENGL_PLATFORM={platform}: they must agree "
                                 f"(unset PYOPENGL_PLATFORM, or set it to {chosen})")
        environ["PYOPENGL_PLATFORM"] = chosen
    return None
