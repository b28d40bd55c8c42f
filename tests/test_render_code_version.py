"""The render code's digest (vsaa.codehash): what it covers, what leaves it unchanged, and the guards built on it
(the render manifest's resume check here; the benchmark's reuse check in tests/test_detection_benchmark.py)."""

from __future__ import annotations

import ast
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from vsaa.codehash import (
    NOT_RENDER_CODE,
    RENDER_CODE_FILES,
    code_fingerprint,
    render_code_files,
    render_code_version,
    render_code_version_at_commit,
)

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("render", "assets", "vsaa")


def _module_file(name: str) -> str | None:
    """Repository-relative file of a module of ours (``vsaa.export.coco`` -> ``vsaa/export/coco.py``)."""
    if name.split(".")[0] not in PACKAGES:
        return None
    base = ROOT.joinpath(*name.split("."))
    for cand in (base.with_suffix(".py"), base / "__init__.py"):
        if cand.is_file():
            return cand.relative_to(ROOT).as_posix()
    return None


def _imports(rel: str) -> set[str]:
    """Files of ours a module imports (absolute and relative, top level or inside functions)."""
    tree = ast.parse((ROOT / rel).read_text(encoding="utf-8"))
    pkg = rel.rsplit("/", 1)[0].replace("/", ".")
    out = set()
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = pkg.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1])
                mod = f"{base}.{node.module}" if node.module else base
            else:
                mod = node.module or ""
            names = [mod] + [f"{mod}.{a.name}" for a in node.names]   # `from . import writer` is a module
        for n in names:
            f = _module_file(n)
            if f and not f.endswith("__init__.py"):
                out.add(f)
    return out


def test_every_module_the_render_code_runs_is_counted_or_declared_not_to_change_pixels():
    tracked = subprocess.run(["git", "ls-files", *PACKAGES], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout.split()
    counted = set(render_code_files(tracked))
    assert {"render/engine.py", "render/sampling.py", "assets/fgterrain.py", "vsaa/scenario.py"} <= counted
    assert not counted & set(NOT_RENDER_CODE)
    for excluded in NOT_RENDER_CODE:
        assert (ROOT / excluded).is_file(), f"NOT_RENDER_CODE names {excluded}, which does not exist"
    missing = {}
    for rel in sorted(counted):
        for dep in _imports(rel):
            if dep not in counted and dep not in NOT_RENDER_CODE:
                missing.setdefault(dep, []).append(rel)
    assert not missing, (f"render code imports modules neither in RENDER_CODE_FILES {RENDER_CODE_FILES} nor in "
                         f"NOT_RENDER_CODE: {missing}")


def _copy_tree(dst: Path) -> Path:
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, dst / pkg, ignore=shutil.ignore_patterns("cache", "__pycache__", "*.pyc"))
    return dst


def test_documentation_edits_keep_the_digest_and_a_code_edit_changes_it(tmp_path):
    tree = _copy_tree(tmp_path / "tree")
    base = render_code_version(tree)
    assert base == render_code_version(ROOT) and len(base) == 16
    eng = tree / "render" / "engine.py"
    text = eng.read_text()
    eng.write_text(text.replace('"""', '"""Another docstring line.\n', 1) + "\n# a comment\n\n")
    assert render_code_version(tree) == base
    (tree / "render" / "check.py").write_text("x = 1\n")           # not render code: `vsaa check`
    (tree / "vsaa" / "features.py").write_text("x = 1\n")          # the evaluation's, not the renderer's
    assert render_code_version(tree) == base
    eng.write_text(text + "\nRENDER_TWEAK = 1\n")
    assert render_code_version(tree) != base
    eng.write_text(text)
    (tree / "assets" / "new_builder.py").write_text("y = 2\n")     # a new asset module counts
    assert render_code_version(tree) != base
    with pytest.raises(ValueError, match="root: .* holds none of the render code files"):
        render_code_version(tmp_path / "empty")


def test_the_digest_of_a_commit_is_that_of_its_tree(tmp_path):
    tree = _copy_tree(tmp_path / "repo")

    def git(*args):
        return subprocess.run(["git", *args], cwd=tree, capture_output=True, text=True, check=True).stdout.strip()

    git("init", "-q")
    git("add", "-A")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "tree")
    head = git("rev-parse", "HEAD")
    assert render_code_version_at_commit(head, tree) == render_code_version(tree)
    (tree / "render" / "engine.py").write_text((tree / "render" / "engine.py").read_text() + "\nX = 1\n")
    assert render_code_version_at_commit(head, tree) != render_code_version(tree)   # uncommitted edits: not in it
    assert render_code_version_at_commit("0" * 40, tree) is None           # a commit the repository lacks
    assert render_code_version_at_commit("unknown (no commit)", tree) is None
    assert render_code_version_at_commit(head, tmp_path / "not-a-repo") is None


def test_fingerprint_ignores_docstrings_not_strings_that_do_something():
    a = 'def f():\n    """Doc."""\n    return "x"\n'
    b = 'def f():\n    # note\n    return "x"\n'
    assert code_fingerprint(a) == code_fingerprint(b)
    assert code_fingerprint(a) != code_fingerprint(a.replace('"x"', '"y"'))
    assert code_fingerprint("def (:") == "unparsed:def (:"


def test_a_render_is_not_resumed_with_other_render_code(tmp_path):
    from render.writer import MANIFEST, check_or_write_manifest

    out = tmp_path / "ds"
    out.mkdir()
    check_or_write_manifest(out, "sig", {"n_frames": 3}, render_code="a" * 16)
    assert json.loads((out / MANIFEST).read_text())["render_code"] == "a" * 16
    check_or_write_manifest(out, "sig", {"n_frames": 3}, render_code="b" * 16)   # no frame yet: nothing mixed
    (out / "frames").mkdir()
    (out / "frames" / "000000.png").write_bytes(b"png")
    check_or_write_manifest(out, "sig", {"n_frames": 3}, render_code="a" * 16)   # the same code resumes
    before = (out / MANIFEST).read_text()
    with pytest.raises(ValueError, match=r"--out: .* holds frames made by other render code .*render_code recorded "
                                         r"a{16}, this code b{16}"):
        check_or_write_manifest(out, "sig", {"n_frames": 3}, render_code="b" * 16)
    assert (out / MANIFEST).read_text() == before


def test_the_checked_frame_and_a_failed_rerender(tmp_path):
    """The frame a check re-renders is the intruder's largest in frame (a flyover: the middle one), and a
    re-render that cannot run is a failed comparison that says why, not an exception."""
    import pandas as pd

    from render.reproduce import probe_frame, verify_by_rerender

    gt = pd.DataFrame({"frame": [0, 1, 2, 3], "in_frame": [True, True, False, True],
                       "span_px": [3.0, 9.0, 20.0, 5.0]})
    assert probe_frame(gt) == 1                                   # frame 2 is larger but out of frame
    assert probe_frame(gt.assign(span_px=float("nan"), in_frame=False)) == 2
    with pytest.raises(ValueError, match="groundtruth: no frames"):
        probe_frame(gt.iloc[:0])
    ds = tmp_path / "ds"
    ds.mkdir()
    gt.to_csv(ds / "groundtruth.csv", index=False)
    cmp, frame = verify_by_rerender(tmp_path / "missing.toml", ds, tmp_path / "scratch")
    assert frame == 1 and not cmp.ok and cmp.reason.startswith("the re-render of frame 1 failed (exit 2)")
    with pytest.raises(ValueError, match=r"frame: 7 is not allowed; expected 0\.\.3"):
        verify_by_rerender(tmp_path / "missing.toml", ds, tmp_path / "scratch", frame=7)


def _fixture_copy(tmp_path, render_code=None, drop=()):
    """The tiny encounter fixture copied, its metadata's render_code set (None: as recorded) and keys dropped."""
    from fixture_paths import need_fixture

    ds = tmp_path / "enc"
    shutil.copytree(need_fixture("encounter"), ds)
    meta = json.loads((ds / "metadata.json").read_text())
    if render_code is not None:
        meta["render_code"] = render_code
    for k in drop:
        meta.pop(k, None)
    (ds / "metadata.json").write_text(json.dumps(meta))
    return ds


def test_vsaa_check_says_which_render_code_made_the_dataset(tmp_path):
    """Today's code passes; other code is a note that leaves the report ok and says how to check it."""
    from render.check import check_dataset, check_render_code

    r = check_render_code(_fixture_copy(tmp_path / "a", render_code=render_code_version()))
    assert r.ok and not r.note and "today's render code" in r.summary
    ds = _fixture_copy(tmp_path / "b", render_code="0" * 16)
    r = check_render_code(ds)
    assert r.ok and r.note and "0" * 16 in r.summary and "--rerender" in r.summary
    assert r.figures["known_by"] == "recorded" and r.figures["render_code_now"] == render_code_version()
    rep = check_dataset(ds)
    assert rep.ok and "[NOTE] render code" in rep.text()
    r = check_render_code(_fixture_copy(tmp_path / "c", drop=("render_code", "git_commit")))
    assert r.note and r.figures["known_by"] == "unknown" and "not known" in r.summary


@pytest.mark.render
def test_vsaa_check_rerender_passes_the_same_pixels_and_fails_others(tmp_path):
    """``vsaa check --rerender``: a real one-frame Blender render from the scenario metadata.json records."""
    pytest.importorskip("bpy")
    import cv2

    from render.check import check_render_code
    from render.reproduce import probe_frame

    ds = _fixture_copy(tmp_path / "a", render_code="0" * 16)
    p = subprocess.run([sys.executable, "-m", "vsaa.cli", "check", str(ds), "--rerender", "--json"],
                       capture_output=True, text=True, timeout=600, check=False)
    assert p.returncode == 0, p.stdout + p.stderr
    res = {r["name"]: r for r in json.loads(p.stdout)["results"]}["render code"]
    assert res["ok"] and not res["note"] and "the same" in res["summary"]
    import pandas as pd

    k = probe_frame(pd.read_csv(ds / "groundtruth.csv"))
    assert res["figures"]["rerendered_frame"] == k
    img = cv2.imread(str(ds / f"frames/{k:06d}.png"), cv2.IMREAD_UNCHANGED)
    img[::3, ::3] = 255 - img[::3, ::3]                  # other pixels in the checked frame
    cv2.imwrite(str(ds / f"frames/{k:06d}.png"), img)
    r = check_render_code(ds, rerender=True)
    assert not r.ok and "not the same" in r.summary
    r = check_render_code(_fixture_copy(tmp_path / "b", render_code="0" * 16, drop=("scenario",)), rerender=True)
    assert not r.ok and "records no scenario" in r.summary
