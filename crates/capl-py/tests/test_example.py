"""The example script runs and learns the §6.1 particle."""

import re
import subprocess
import sys

from conftest import ROOT


def test_particle_example(tmp_path):
    script = ROOT / "examples" / "python" / "particle.py"
    figure = tmp_path / "particle.png"
    r = subprocess.run([sys.executable, str(script), str(figure)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    normals = re.findall(r"w_A = \[\s*([-\d.]+)\s+([-\d.]+)\s+([-\d.]+)\s*\]", r.stdout)
    assert len(normals) == 2
    for a, b, c in normals:
        # ±(0, ∓0.866, 0.5): the plane normals of the demonstrations (either sign).
        v = [float(a), float(b), float(c)]
        assert abs(v[0]) < 1e-3 and abs(abs(v[1]) - 0.866) < 1e-3 and abs(abs(v[2]) - 0.5) < 1e-3
    radius = float(re.search(r"radius ([\d.]+)", r.stdout).group(1))
    assert abs(radius - 1.0) < 1e-2
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        assert "no figure" in r.stdout
    else:
        assert figure.exists()


def test_the_package_docstring_example():
    import doctest

    import capl

    result = doctest.testmod(capl)
    assert result.attempted > 0 and result.failed == 0
