"""What a body of Python source *does*, as a digest (bpy-free): the detections cache and the render-code check.

Two caches rest on it. The benchmark redoes cached detections when the detection code changed
(``evaluation.detection.io.code_version``), and refuses to score a rendered dataset whose renderer code is not
today's unless a re-render of one of its frames shows the pixels are the same
(:func:`render_code_version`, recorded in every dataset's ``metadata.json`` as ``render_code``;
docs/dataset_identity.md). Both fingerprint each module's syntax tree without docstrings, so an edit of
documentation, comments or layout changes neither.
"""

from __future__ import annotations

import ast
import hashlib
import subprocess
from collections.abc import Callable, Iterable
from pathlib import Path

__all__ = ["NOT_RENDER_CODE", "RENDER_CODE_FILES", "code_fingerprint", "recorded_render_code", "render_code_files",
           "render_code_version", "render_code_version_at_commit", "sources_digest"]

ROOT = Path(__file__).resolve().parent.parent

# What decides a dataset's pixels, masks and ground truth: the renderer and the asset builders whole, and the
# world-model modules they run (scenario -> plan -> poses -> ground truth -> files). Globs relative to the
# repository root. tests/test_render_code_version.py holds that every vsaa module these import is listed
# here or in NOT_RENDER_CODE, so a new dependency cannot slip past.
RENDER_CODE_FILES = ("render/*.py", "assets/*.py", "vsaa/aircraft.py", "vsaa/camera.py", "vsaa/conventions.py",
                     "vsaa/dataset.py", "vsaa/geodesy.py", "vsaa/groundtruth.py", "vsaa/paths.py",
                     "vsaa/scenario.py", "vsaa/export/coco.py", "vsaa/export/source.py")
# Modules in those folders, or imported by them, that only read, check, compare or schedule: a change there
# does not change what a render writes.
NOT_RENDER_CODE = {
    "render/check.py": "`vsaa check`: reads a finished dataset",
    "render/cli.py": "argument parsing of `vsaa render` / `vsaa check`",
    "render/fixtures.py": "re-renders the test fixtures through `vsaa render`",
    "render/reproduce.py": "compares a re-render with a dataset",
    "vsaa/codehash.py": "this digest",
    "vsaa/commands.py": "the command line's shared helpers",
    "vsaa/fanout.py": "process and Dask scheduling (Cycles' output does not depend on it, SPEC §4)",
    "vsaa/identity.py": "compares recorded scenarios",
}


def code_fingerprint(source: str, filename: str = "<source>") -> str:
    """The code of one module as a canonical string: :func:`ast.dump` of its syntax tree (no line numbers)
    without the docstrings of the module, its classes and functions, nor any other statement that is a bare
    string constant (it does nothing). Comments, blank lines and formatting are not in the tree.

    A module whose behaviour read its own ``__doc__`` would change without changing this; none of the
    fingerprinted modules does (command-line help lives in modules the digests leave out). A file that does
    not parse is fingerprinted by its text (its import fails anyway).
    """
    try:
        tree = ast.parse(source, filename=filename)
    except SyntaxError:
        return "unparsed:" + source
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list):
            node.body = [s for s in body if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant)
                                                 and isinstance(s.value.value, str))]
    return ast.dump(tree, include_attributes=False)


def sources_digest(named_sources: Iterable[tuple[str, str]]) -> str:
    """sha256 (first 16 hex digits) over ``(name, source)`` pairs in name order, each by :func:`code_fingerprint`."""
    h = hashlib.sha256()
    for name, text in sorted(named_sources):
        h.update(name.encode())
        h.update(b"\0")
        h.update(code_fingerprint(text, name).encode())
        h.update(b"\0")
    return h.hexdigest()[:16]


def _matches(rel: str, pattern: str) -> bool:
    return Path(rel).match(pattern) and rel.count("/") == pattern.count("/")


def render_code_files(candidates: Iterable[str]) -> list[str]:
    """The repository-relative paths among ``candidates`` that :data:`RENDER_CODE_FILES` counts as render code."""
    return sorted(r for r in set(candidates) if r not in NOT_RENDER_CODE
                  and any(_matches(r, p) for p in RENDER_CODE_FILES))


def render_code_version(root: str | Path | None = None) -> str:
    """The digest of the render code in a source tree (:data:`RENDER_CODE_FILES` less :data:`NOT_RENDER_CODE`).

    Parameters
    ----------
    root : path or None
        Repository root (None: the one this package lies in).

    Returns
    -------
    str
        16 hex digits; equal for two trees whose render code differs only in docstrings, comments or layout.
    """
    root = ROOT if root is None else Path(root)
    found = [p.relative_to(root).as_posix() for pat in RENDER_CODE_FILES for p in root.glob(pat)]
    files = render_code_files(found)
    if not files:
        raise ValueError(f"root: {root} holds none of the render code files {RENDER_CODE_FILES}")
    return sources_digest((r, (root / r).read_text(encoding="utf-8")) for r in files)


def render_code_version_at_commit(commit: str, repo: str | Path | None = None,
                                  run: Callable | None = None) -> str | None:
    """:func:`render_code_version` of the tree a git commit records, or None where git or the commit is missing.

    For datasets rendered before ``render_code`` was recorded: their ``git_commit`` names the tree (the working
    tree's uncommitted changes at render time were not recorded, so this is what the commit held, no more).
    """
    repo = ROOT if repo is None else Path(repo)
    run = run or (lambda args: subprocess.run(["git", *args], cwd=repo, capture_output=True, timeout=60, check=False))
    if not isinstance(commit, str) or len(commit) < 7 or not all(c in "0123456789abcdef" for c in commit.lower()):
        return None
    try:
        ls = run(["ls-tree", "-r", "--name-only", commit, "--", "render", "assets", "vsaa"])
        if ls.returncode != 0:
            return None
        files = render_code_files(ls.stdout.decode().split("\n"))
        texts = []
        for rel in files:
            show = run(["show", f"{commit}:{rel}"])
            if show.returncode != 0:
                return None
            texts.append((rel, show.stdout.decode("utf-8")))
    except (OSError, subprocess.SubprocessError, UnicodeDecodeError):
        return None
    return sources_digest(texts) if texts else None


def recorded_render_code(meta: dict, cache: dict | None = None) -> tuple[str | None, str]:
    """The render code a dataset's ``metadata.json`` names, and how that is known.

    Parameters
    ----------
    meta : dict
        The dataset's metadata.
    cache : dict, optional
        ``git_commit -> digest`` of commits already looked up (filled in; one ``git show`` per file each).

    Returns
    -------
    (str or None, str)
        The digest and ``"recorded"`` (``render_code``, since 2026-12-25), ``"git commit X"`` (older datasets:
        the tree of their ``git_commit`` in this repository) or ``"unknown"`` (neither: the digest is None).
    """
    code = meta.get("render_code")
    if isinstance(code, str) and code:
        return code, "recorded"
    commit = meta.get("git_commit")
    cache = {} if cache is None else cache
    if isinstance(commit, str) and commit:
        if commit not in cache:
            cache[commit] = render_code_version_at_commit(commit)
        if cache[commit]:
            return cache[commit], f"git commit {commit[:12]}"
    return None, "unknown"
