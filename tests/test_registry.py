"""Plugin registration: every file under plugins/ registers, per variant, after the variant is set."""

import subprocess
import sys

import pytest

from conftest import REPO


def test01_every_plugin_file_registers(variant_llvm_ad_rgb):
    import mitsuba as mi
    from mirrorenv.rendering import registry
    keys = registry.register()
    files = {f"{p.parent.name}/{p.stem}" for p in registry.plugin_files()}
    assert registry.failed.get(mi.variant(), {}) == {}
    assert set(keys) == files


def test02_import_sets_default_variant_and_registers():
    # A fresh interpreter: importing mirrorenv alone must leave llvm_ad_rgb active and
    # XML using a plugin-free scene loadable; plugin modules are imported for it only.
    code = ("import mirrorenv, mitsuba as mi, sys;"
            "print(mi.variant());"
            "print(all('_llvm_ad_rgb.' in m for m in sys.modules if m.startswith('mirrorenv.plugins._')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["llvm_ad_rgb", "True"]


def test03_existing_variant_is_kept():
    code = ("import mitsuba as mi; mi.set_variant('scalar_rgb'); import mirrorenv; print(mi.variant())")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "scalar_rgb"


def test04_switch_variant_and_register_again(variant_llvm_ad_rgb):
    # Plugin classes derive from variant-specific bases: switching must import them anew.
    import mitsuba as mi
    import mirrorenv
    from mirrorenv.rendering import registry
    mods_rgb = dict(registry._registered["llvm_ad_rgb"])
    try:
        mirrorenv.set_variant("llvm_ad_mono")
        mods_mono = registry._registered["llvm_ad_mono"]
        assert set(mods_mono) == set(mods_rgb)
        for key in mods_rgb:
            assert mods_mono[key] is not mods_rgb[key]
        # Registering twice is a no-op.
        assert registry.register() == sorted(mods_mono)
    finally:
        mirrorenv.set_variant("llvm_ad_rgb")
    assert mi.variant() == "llvm_ad_rgb"
    back = registry._registered["llvm_ad_rgb"]
    assert set(back) == set(mods_rgb)
    # Emitters and BSDFs are kept; Mitsuba rebuilt its AD integrators at the switch, so
    # the integrator plugins were imported again and derive from the current class.
    for key in mods_rgb:
        if not key.startswith("integrators/"):
            assert back[key] is mods_rgb[key]
    import mitsuba.ad  # noqa: F401
    for name in ("mirror", "envmapping"):
        assert isinstance(mi.load_dict({"type": name}), mi.ad.common.ADIntegrator)


def test05_unknown_variant():
    import mirrorenv
    with pytest.raises(ValueError, match=r"unknown Mitsuba variant 'llvm_rgb_typo'"):
        mirrorenv.set_variant("llvm_rgb_typo")


def test06_plugins_are_installed_with_the_package():
    from mirrorenv.rendering import registry
    root = registry.plugins_dir()
    assert root.resolve() == (REPO / "plugins").resolve()
    for kind in registry.KINDS:
        assert (root / kind).is_dir()
