"""Label files: ``<dataset>/labels/<annotator>.csv`` (SPEC §5), validated and written atomically.

Columns, in order: ``frame, left_u, left_v, right_u, right_v, left_visible, right_visible, annotator,
seconds_spent, labelled_at`` (the SPEC §5 set), then the tool's own ``done, left_state, right_state``.

- ``left_u`` ... ``right_v``: float pixels in the pixel-centre convention of :mod:`vsaa.conventions`
  (integer = pixel centre, top-left centre (0, 0)); empty when the tip is not placed.
- ``left_visible``/``right_visible``: 1 when the tip is placed and seen, else 0.
- ``left_state``/``right_state``: ``visible``, ``hidden`` (occluded or not discernible; a position, if
  any, is the annotator's estimate) or ``out_of_frame`` (no position).
- ``seconds_spent``: active time on the frame; ``labelled_at``: UTC ISO 8601 time of the last change;
  ``done``: 1 when the annotator marked the frame finished.
- ``reviewed_at``: UTC time the ground truth of the frame was first shown to this annotator (review
  mode; set by the server, never by the page, and kept through every later save);
  ``edited_after_review``: 1 once the tips or ``done`` changed after that (the label is no longer blind).

Every change rewrites the whole file into a temporary file in the same folder, fsyncs it and
``os.replace``s it over the old one, so a crash leaves either the old or the new file, never a torn one.
One process at a time may write an annotator's file (an ``fcntl`` lock on ``labels/.NAME.lock``).
"""

from __future__ import annotations

import csv
import datetime as _dt
import fcntl
import io
import math
import os
import re
import tempfile
import threading
from dataclasses import dataclass, replace
from pathlib import Path

__all__ = [
    "ANNOTATOR_RE",
    "COLUMNS",
    "SPEC_COLUMNS",
    "TIP_STATES",
    "FrameLabel",
    "LabelStore",
    "Tip",
    "labels_dir",
    "parse_label_payload",
    "read_labels",
    "validate_annotator",
]

SPEC_COLUMNS = ["frame", "left_u", "left_v", "right_u", "right_v", "left_visible", "right_visible",
                "annotator", "seconds_spent", "labelled_at"]
COLUMNS = SPEC_COLUMNS + ["done", "left_state", "right_state", "reviewed_at", "edited_after_review"]
TIP_STATES = ("visible", "hidden", "out_of_frame")
ANNOTATOR_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
MAX_SECONDS = 1e7


def validate_annotator(name) -> str:
    """Return ``name`` if it is a safe annotator name, else raise ValueError.

    Allowed: 1-64 characters, ASCII letters, digits, ``_`` and ``-``, starting with a letter or digit
    (it becomes a file name: no dots, slashes or spaces).
    """
    if not isinstance(name, str) or not ANNOTATOR_RE.match(name):
        raise ValueError(f"--annotator: {name!r} is not allowed; expected 1-64 characters of "
                         "A-Z a-z 0-9 _ - starting with a letter or digit")
    return name


def labels_dir(dataset_root) -> Path:
    return Path(dataset_root) / "labels"


@dataclass(frozen=True, kw_only=True)
class Tip:
    """One wingtip: position in float pixels (pixel-centre convention) or None, and its state."""

    u: float | None = None
    v: float | None = None
    state: str = "visible"

    @property
    def placed(self) -> bool:
        return self.u is not None and self.v is not None

    @property
    def visible_flag(self) -> int:
        return int(self.placed and self.state == "visible")

    def to_dict(self) -> dict:
        return {"u": self.u, "v": self.v, "state": self.state}


@dataclass(frozen=True, kw_only=True)
class FrameLabel:
    """The label of one frame by one annotator."""

    frame: int
    left: Tip = Tip()
    right: Tip = Tip()
    done: bool = False
    seconds_spent: float = 0.0
    labelled_at: str = ""
    annotator: str = ""
    reviewed_at: str = ""
    edited_after_review: bool = False

    @property
    def decided(self) -> bool:
        """Both tips placed or marked out of frame (what a frame needs before its ground truth is shown)."""
        return all(t.placed or t.state == "out_of_frame" for t in (self.left, self.right))

    def to_dict(self) -> dict:
        return {"frame": self.frame, "left": self.left.to_dict(), "right": self.right.to_dict(),
                "done": self.done, "seconds_spent": self.seconds_spent, "labelled_at": self.labelled_at,
                "annotator": self.annotator, "reviewed_at": self.reviewed_at,
                "edited_after_review": self.edited_after_review}

    def to_row(self) -> dict:
        def num(x, nd=4):
            return "" if x is None else repr(round(float(x), nd))
        return {"frame": str(self.frame), "left_u": num(self.left.u), "left_v": num(self.left.v),
                "right_u": num(self.right.u), "right_v": num(self.right.v),
                "left_visible": str(self.left.visible_flag), "right_visible": str(self.right.visible_flag),
                "annotator": self.annotator, "seconds_spent": num(self.seconds_spent, 2),
                "labelled_at": self.labelled_at, "done": str(int(self.done)),
                "left_state": self.left.state, "right_state": self.right.state,
                "reviewed_at": self.reviewed_at, "edited_after_review": str(int(self.edited_after_review))}


class _Bad(ValueError):
    pass


def _number(obj, key, where):
    val = obj.get(key)
    if val is None:
        return None
    if isinstance(val, bool) or not isinstance(val, (int, float)):
        raise _Bad(f"{where}.{key}: {val!r} is not allowed; expected a number or null")
    if not math.isfinite(val):
        raise _Bad(f"{where}.{key}: {val!r} is not allowed; expected a finite number")
    return float(val)


def _parse_tip(obj, where, width_px, height_px) -> Tip:
    if not isinstance(obj, dict):
        raise _Bad(f"{where}: {obj!r} is not allowed; expected an object {{u, v, state}}")
    extra = set(obj) - {"u", "v", "state"}
    if extra:
        raise _Bad(f"{where}: unknown keys {sorted(extra)}; allowed: u, v, state")
    state = obj.get("state", "visible")
    if state not in TIP_STATES:
        raise _Bad(f"{where}.state: {state!r} is not allowed; allowed: {list(TIP_STATES)}")
    u, v = _number(obj, "u", where), _number(obj, "v", where)
    if (u is None) != (v is None):
        raise _Bad(f"{where}: u and v must both be numbers or both null (got u={u!r}, v={v!r})")
    if u is not None:
        if not (-0.5 <= u <= width_px - 0.5):
            raise _Bad(f"{where}.u: {u!r} is outside the image; allowed [-0.5, {width_px - 0.5}]")
        if not (-0.5 <= v <= height_px - 0.5):
            raise _Bad(f"{where}.v: {v!r} is outside the image; allowed [-0.5, {height_px - 0.5}]")
        if state == "out_of_frame":
            raise _Bad(f"{where}: a tip marked out_of_frame cannot have a position in the image")
    return Tip(u=u, v=v, state=state)


def parse_label_payload(obj, *, frame: int, width_px: int, height_px: int, annotator: str) -> FrameLabel:
    """Validate a label sent by the page and build a :class:`FrameLabel` (time stamped now).

    Parameters
    ----------
    obj : dict
        ``{"left": {"u", "v", "state"}, "right": {...}, "done": bool, "seconds_spent": number}``;
        ``u``/``v`` null or finite numbers inside [-0.5, W-0.5] x [-0.5, H-0.5].

    Raises
    ------
    ValueError
        With a message naming the offending field.
    """
    if not isinstance(obj, dict):
        raise _Bad(f"body: expected a JSON object, got {type(obj).__name__}")
    extra = set(obj) - {"left", "right", "done", "seconds_spent", "frame"}
    if extra:
        raise _Bad(f"body: unknown keys {sorted(extra)}; allowed: left, right, done, seconds_spent")
    if "frame" in obj and obj["frame"] != frame:
        raise _Bad(f"body.frame: {obj['frame']!r} does not match the URL's frame {frame}")
    left = _parse_tip(obj.get("left", {}), "left", width_px, height_px)
    right = _parse_tip(obj.get("right", {}), "right", width_px, height_px)
    done = obj.get("done", False)
    if not isinstance(done, bool):
        raise _Bad(f"done: {done!r} is not allowed; expected true or false")
    secs = _number(obj, "seconds_spent", "body")
    secs = 0.0 if secs is None else secs
    if not (0.0 <= secs <= MAX_SECONDS):
        raise _Bad(f"body.seconds_spent: {secs!r} is not allowed; expected 0 <= seconds_spent <= {MAX_SECONDS:g}")
    now = _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
    return FrameLabel(frame=frame, left=left, right=right, done=done, seconds_spent=secs,
                      labelled_at=now, annotator=annotator)


def _cell_float(s):
    s = (s or "").strip()
    if s == "" or s.lower() == "nan":
        return None
    x = float(s)
    return x if math.isfinite(x) else None


def read_labels(path) -> dict[int, FrameLabel]:
    """Read a label CSV into ``{frame: FrameLabel}``; files with only the SPEC columns are accepted.

    A tip without ``*_state`` is ``visible`` when ``*_visible`` is 1, else ``hidden`` (placed) or
    ``out_of_frame`` (not placed).
    """
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            return _read_label_rows(path, csv.DictReader(fh))
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text (UTF-8) label CSV") from None
    except csv.Error as exc:
        raise ValueError(f"{path}: not a readable label CSV ({exc})") from None


def _read_label_rows(path, reader) -> dict[int, FrameLabel]:
    out: dict[int, FrameLabel] = {}
    missing = [c for c in SPEC_COLUMNS if c not in (reader.fieldnames or [])]
    if missing:
        raise ValueError(f"{path}: missing columns {missing}")
    for n, row in enumerate(reader, start=2):
        if None in row or any(v is None for v in row.values()):
            raise ValueError(f"{path}: row {n} has {'more' if None in row else 'fewer'} cells than the header")
        try:
            frame = int(row["frame"])
            if frame < 0:
                raise ValueError
        except ValueError:
            raise ValueError(f"{path}: row {n}, column frame: {row['frame']!r} is not allowed; expected an "
                             "integer >= 0") from None
        for c in ("left_u", "left_v", "right_u", "right_v", "seconds_spent"):
            try:
                _cell_float(row.get(c))
            except ValueError:
                raise ValueError(f"{path}: row {n}, column {c}: {row[c]!r} is not allowed; expected a number "
                                 "or empty") from None
        tips = []
        for side in ("left", "right"):
            u, v = _cell_float(row[f"{side}_u"]), _cell_float(row[f"{side}_v"])
            if u is None or v is None:
                u = v = None
            state = (row.get(f"{side}_state") or "").strip()
            if state not in TIP_STATES:
                vis = (row.get(f"{side}_visible") or "0").strip().lower() in ("1", "true", "2")
                state = "visible" if vis else ("hidden" if u is not None else "out_of_frame")
            tips.append(Tip(u=u, v=v, state=state))
        secs = _cell_float(row.get("seconds_spent")) or 0.0
        done = (row.get("done") or "0").strip().lower() in ("1", "true")
        out[frame] = FrameLabel(frame=frame, left=tips[0], right=tips[1], done=done,
                                seconds_spent=secs, labelled_at=row.get("labelled_at") or "",
                                annotator=row.get("annotator") or "",
                                reviewed_at=(row.get("reviewed_at") or "").strip(),
                                edited_after_review=(row.get("edited_after_review") or "0").strip().lower()
                                in ("1", "true"))
    return out


def _csv_line(label: FrameLabel) -> str:
    buf = io.StringIO()
    csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n").writerow(label.to_row())
    return buf.getvalue()


_HEADER = ",".join(COLUMNS) + "\n"


def _file_mode(path: Path) -> int:
    """The label file's own permissions, else the dataset's (its metadata.json), else the umask's."""
    for p in (path, path.parent.parent / "metadata.json", path.parent.parent / "groundtruth.csv"):
        try:
            return p.stat().st_mode & (0o7777 if p == path else 0o666)
        except OSError:
            continue
    um = os.umask(0)
    os.umask(um)
    return 0o666 & ~um


def _atomic_write_text(path: Path, text: str) -> None:
    mode = _file_mode(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, mode)  # mkstemp makes 0600 files; keep the dataset's mode
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    try:  # make the rename durable
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


class LabelStore:
    """One annotator's labels of one dataset, kept in memory and on disk in lock-step.

    Parameters
    ----------
    dataset_root : str or Path
    annotator : str
        Validated with :func:`validate_annotator`.
    lock : bool
        Take the per-annotator lock (one writer per file); released by :meth:`close` or process exit.
    """

    def __init__(self, dataset_root, annotator: str, *, lock: bool = True):
        self.annotator = validate_annotator(annotator)
        self.dir = labels_dir(dataset_root)
        self.path = self.dir / f"{annotator}.csv"
        if self.path.exists():
            read_labels(self.path)  # a damaged file is refused before anything is created beside it
        self.dir.mkdir(exist_ok=True)
        self._mutex = threading.Lock()
        self._lock_fh = None
        if lock:
            fh = open(self.dir / f".{annotator}.lock", "a+")  # noqa: SIM115 - held for the session
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                fh.close()
                raise ValueError(f"--annotator: {annotator!r} already has a labelling session open on this "
                                 "dataset (another process holds its lock); close it or pick another name")
            self._lock_fh = fh
            for stale in self.dir.glob(f".{annotator}.csv.*.tmp"):  # a write killed mid-way; we hold the lock
                try:
                    stale.unlink()
                except OSError:
                    pass
        self.labels: dict[int, FrameLabel] = read_labels(self.path) if self.path.exists() else {}
        self._lines: dict[int, str] = {f: _csv_line(lab) for f, lab in self.labels.items()}

    def close(self) -> None:
        if self._lock_fh is not None:
            try:
                fcntl.flock(self._lock_fh.fileno(), fcntl.LOCK_UN)
            finally:
                self._lock_fh.close()
                self._lock_fh = None

    def get(self, frame: int) -> FrameLabel | None:
        with self._mutex:
            return self.labels.get(frame)

    def put(self, label: FrameLabel) -> FrameLabel:
        """Store ``label`` (annotator forced to this store's) and rewrite the file atomically."""
        with self._mutex:
            old = self.labels.get(label.frame)
            label = replace(label, annotator=self.annotator)
            if old is not None and old.reviewed_at:  # the page cannot clear the trace of a review
                changed = (old.left, old.right, old.done) != (label.left, label.right, label.done)
                label = replace(label, reviewed_at=old.reviewed_at,
                                edited_after_review=old.edited_after_review or changed)
            self._write_with(label)
        return label

    def mark_reviewed(self, frame: int) -> FrameLabel:
        """Record (once) that the ground truth of ``frame`` was shown; returns the label."""
        with self._mutex:
            lab = self.labels[frame]
            if not lab.reviewed_at:
                now = _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
                lab = replace(lab, reviewed_at=now)
                self._write_with(lab)
            return lab

    def _write_with(self, label: FrameLabel) -> None:
        """Rewrite the file with ``label`` in place of its frame's row (caller holds the mutex)."""
        line = _csv_line(label)
        for f, lab in self.labels.items():  # rows added behind the store's back (tests, tools)
            if f not in self._lines:
                self._lines[f] = _csv_line(lab)
        lines = dict(self._lines)
        lines[label.frame] = line
        _atomic_write_text(self.path, _HEADER + "".join(lines[f] for f in sorted(lines)))
        self._lines = lines
        self.labels = {**self.labels, label.frame: label}

    def snapshot(self) -> dict[int, FrameLabel]:
        with self._mutex:
            return dict(self.labels)
