"""Mie Sky: physically based Earth and Mars skies (Blender extension and legacy add-on).

World properties → Mie Sky: pick a preset, set the sun, press Bake. The bake runs in a
background thread with progress in the status bar (Esc cancels, the last good sky stays);
in background mode (``blender -b``) and from the ``bpy`` module it runs synchronously.
Everything the panel does is also available from :mod:`blender_addon.api`.
"""
from __future__ import annotations

import sys
from pathlib import Path

bl_info = {
    "name": "Mie Sky",
    "author": "Mie Sky developers",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "Properties > World > Mie Sky",
    "description": "Physically based Earth and Mars skies from Mie theory and Bruneton's tables",
    "category": "Lighting",
}

# In an installed extension the core packages are bundled beside this file.
_VENDOR = Path(__file__).resolve().parent / "vendor"
_WHEELS = Path(__file__).resolve().parent / "wheels"


def _unpack_wheels_for_legacy_install() -> None:
    """Blender installs the manifest's wheels for an extension only; a legacy add-on
    install of the same zip unpacks them into vendor/ once (wheels are zip archives)."""
    if (__package__ or "").startswith("bl_ext.") or not _WHEELS.is_dir():
        return
    import zipfile

    names = "\n".join(sorted(p.name for p in _WHEELS.glob("*.whl")))
    marker = _VENDOR / ".unpacked-wheels"
    if not names or (marker.is_file() and marker.read_text() == names):
        return
    _VENDOR.mkdir(exist_ok=True)
    for wheel in sorted(_WHEELS.glob("*.whl")):
        with zipfile.ZipFile(wheel) as z:
            z.extractall(_VENDOR)
    marker.write_text(names)


_unpack_wheels_for_legacy_install()
if _VENDOR.is_dir() and str(_VENDOR) not in sys.path:
    sys.path.insert(0, str(_VENDOR))

from mie_core.atmosphere.spec import set_user_presets_dir  # noqa: E402

from . import handlers, operators, properties, ui  # noqa: E402
from .cache import user_presets_dir  # noqa: E402

_MODULES = (properties, handlers, operators, ui)


def register():
    for module in _MODULES:
        module.register()
    set_user_presets_dir(user_presets_dir())  # the user's own presets join the list


def unregister():
    set_user_presets_dir(None)
    for module in reversed(_MODULES):
        module.unregister()
