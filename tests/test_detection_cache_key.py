"""The detection cache key (``io.code_version``) follows what the code does, not how it is documented (issue 13).

A docstring, comment or formatting edit of a detection module keeps the key (the benchmark reuses its
cached detections); any change of code, a renamed module or an added module changes it; the scoring and
reporting modules stay out of it.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from evaluation.detection import io as det_io
from evaluation.detection.io import code_fingerprint, code_version

PACKAGE = Path(det_io.__file__).parent


def _copy(tmp_path) -> Path:
    d = tmp_path / "detection"
    d.mkdir()
    for f in PACKAGE.glob("*.py"):
        shutil.copy(f, d / f.name)
    return d


def _edit(path: Path, old: str, new: str):
    s = path.read_text(encoding="utf-8")
    assert old in s, f"{old!r} not in {path.name}"
    path.write_text(s.replace(old, new, 1), encoding="utf-8")


def test_copy_of_the_package_has_the_package_key(tmp_path):
    assert code_version(_copy(tmp_path)) == code_version()


def test_docstring_comment_and_layout_edits_keep_the_key(tmp_path):
    d = _copy(tmp_path)
    key = code_version(d)
    sz = d / "sztaki.py"
    # module docstring, a class docstring, a function docstring, comments, blank lines, line breaks
    _edit(sz, '"""The thesis group\'s detector', '"""The thesis group\'s detector (docstring edited)')
    _edit(sz, "Options of :class:`SztakiDetector`", "Options (edited) of :class:`SztakiDetector`")
    _edit(sz, "Zero-sum centre-surround response", "A zero-sum centre-surround response (edited)")
    _edit(sz, "    edge_k: float = 4.0\n", "    # a new comment line\n    edge_k: float = 4.0  # trailing comment\n\n")
    _edit(sz, "def _robust_sigma(x: np.ndarray) -> float:\n",
          "def _robust_sigma(\n    x: np.ndarray,\n) -> float:\n    # why: a comment\n")
    _edit(d / "kernels.py", "# -- centre-surround box sums", "# -- (edited) centre-surround box sums")
    # a function that had only a docstring gets another one; a bare string statement inside a body
    _edit(d / "confirm.py", "        raise NotImplementedError",
          '        "a bare string: no effect"\n        raise NotImplementedError')
    assert code_version(d) == key
    # the scoring / reporting modules are not detection code at all
    _edit(d / "metrics.py", "import", "import math  # noqa\nimport")
    assert code_version(d) == key


def test_code_edits_change_the_key(tmp_path):
    d = _copy(tmp_path)
    key = code_version(d)
    sz = d / "sztaki.py"
    _edit(sz, "    edge_k: float = 4.0\n", "    edge_k: float = 4.5\n")        # a default
    k1 = code_version(d)
    assert k1 != key
    _edit(sz, "edge_k: float = 4.5", "edge_k: float = 4.0")                     # back: the same key again
    assert code_version(d) == key
    _edit(d / "kernels.py", "r = c / nc - (s - c) / nr", "r = c / nc - (s + c) / nr")   # an operator
    assert code_version(d) != key
    shutil.copy(PACKAGE / "kernels.py", d / "kernels.py")
    assert code_version(d) == key
    (d / "extra_detector.py").write_text("X = 1\n", encoding="utf-8")             # a new module
    assert code_version(d) != key
    (d / "extra_detector.py").unlink()
    (d / "sztaki.py").rename(d / "sztaki2.py")                                   # a renamed module
    assert code_version(d) != key


def test_fingerprint_strips_docstrings_only():
    a = 'def f(x):\n    """Doc."""\n    return x + 1\n'
    b = 'def f(x):\n    # comment\n\n    return (x +\n            1)\n'
    c = 'def f(x):\n    """Doc."""\n    return x + 2\n'
    s = 'def f(x):\n    return "x + 1"\n'                   # a string that is a value, not a docstring
    assert code_fingerprint(a) == code_fingerprint(b)
    assert code_fingerprint(a) != code_fingerprint(c)
    assert code_fingerprint(s) != code_fingerprint('def f(x):\n    return "x + 2"\n')
    assert code_fingerprint("def (:\n") != code_fingerprint("def ):\n")       # unparsable: by its text
