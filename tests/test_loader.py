"""LAMMPS loads from the venv with no environment variable set by the user."""
import os
import subprocess
import sys


def clean_env():
    """The environment without the loader variables a user might have set."""
    return {k: v for k, v in os.environ.items() if k not in ("LD_LIBRARY_PATH", "LD_PRELOAD")}


def test_lammps_loads_without_ld_library_path():
    env = clean_env()
    code = ("import lammps_plugin as lp; L = lp.new_lammps(); "
            "print(L.version(), L.has_package('GRANULAR'), L.has_package('EXTRA-FIX'))")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    version, granular, extra_fix = out.stdout.split()
    assert int(version) >= 20250722
    assert granular == "True" and extra_fix == "True"


def test_plain_import_fails_without_preload():
    """The problem the loader solves is real (guards against a no-op loader)."""
    env = clean_env()
    code = "import lammps; lammps.lammps(cmdargs=['-log','none','-screen','none'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode != 0 and "libmpi" in (out.stderr + out.stdout)


def test_import_of_the_package_makes_the_wheel_loadable():
    """A user's own script: `import lammps_plugin`, then plain `from lammps import lammps`."""
    env = clean_env()
    code = ("import lammps_plugin; from lammps import lammps; "
            "L = lammps(cmdargs=['-log', 'none', '-screen', 'none']); print(L.version()); L.close()")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.split()[-1]) >= 20250722
