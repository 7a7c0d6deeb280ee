"""Lightmap sequences over time, without Blender: frame ranges, file names, the
frame loop with its incremental updates, and the replay that makes farm chunks deterministic.

A sequence is the frames `start, start + step, ..., <= end`. Its solver state at frame N
depends on every frame before N: AR refines the mesh where each frame's lights were, and the
Jacobi sweeps of each update start from the previous frame's radiosities. So a chunk
`A:B` of a sequence that begins at S replays the updates of frames S .. A - step without
writing anything (`frame_plan`), then writes A .. B. The solver is deterministic (README:
results depend on the seed, not on the thread count or timing), so the replayed state is the
single run's state and the chunk writes the same files, byte for byte.

`SequenceRunner` is the loop: for each planned frame it asks the Blender glue for the frame's
inputs (`FrameInputs`: the desired lights and a hash of what a full solve depends on), makes a
new solver when that hash changed (the first frame, or geometry, materials or an area light
that moved), applies the lights (the first frame of a solver by NAIVE: one full solve with
them; later frames by the chosen method through core.lightsync, in one edit_lights call) and
lets the glue write the frame. It is a generator, so a modal operator can run one frame per
timer tick and stop between frames (cancel).

`DilationPlan` is core.lightmap.dilate with its gathers found once per lightmap: the margins
depend on the texel mask alone, which a sequence keeps from frame to frame.
"""

from __future__ import annotations

import dataclasses
import os
import re
import time
from typing import Any, Callable, Iterator, List, Optional

import numpy as np

from .lightsync import LightSync

FRAME_DIGITS = 4  # "####": Blender's default frame padding
METHODS = ("naive", "ar", "fe")
_FRAMES = re.compile(r"^\s*(-?\d+)\s*:\s*(-?\d+)\s*(?::\s*(\d+)\s*)?$")
_LAST_DIGITS = re.compile(r"(\d+)(?!.*\d)")


class SequenceError(ValueError):
    """Bad sequence input (frame range, chunk start); the message names what and where."""


@dataclasses.dataclass(frozen=True)
class FrameRange:
    """Frames start, start + step, ... up to end (inclusive); step >= 1, end >= start."""

    start: int
    end: int
    step: int = 1

    def __post_init__(self) -> None:
        for name in ("start", "end", "step"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise SequenceError(f"frame {name} must be an int, got {value!r}")
        if self.step < 1:
            raise SequenceError(f"frame step must be >= 1, got {self.step}")
        if self.end < self.start:
            raise SequenceError(f"frame end {self.end} is before frame start {self.start}")

    @property
    def frames(self) -> List[int]:
        return list(range(self.start, self.end + 1, self.step))

    def __len__(self) -> int:
        return (self.end - self.start) // self.step + 1

    def __str__(self) -> str:
        return f"{self.start}:{self.end}:{self.step}"


def parse_frames(text: str) -> FrameRange:
    """'A:B' or 'A:B:STEP' (inclusive, as Blender's frame range) -> FrameRange."""
    match = _FRAMES.match(str(text))
    if match is None:
        raise SequenceError(f"frames must look like A:B or A:B:STEP (e.g. 1:240 or 1:240:2), "
                            f"got {text!r}")
    start, end = int(match[1]), int(match[2])
    return FrameRange(start, end, int(match[3]) if match[3] else 1)


@dataclasses.dataclass(frozen=True)
class PlannedFrame:
    """One frame of a run: `write` False for a frame that is only replayed (a chunk's frames
    before its own range), True for a frame whose files are written."""

    frame: int
    write: bool


def frame_plan(frames: FrameRange, sequence_start: Optional[int] = None) -> List[PlannedFrame]:
    """The frames a run visits: the sequence's frames from `sequence_start` (default: the
    range's own start, i.e. no replay) up to frames.start - step replayed, then `frames`.

    The sequence is sequence_start, sequence_start + step, ...; a chunk's start must be one
    of its frames (SequenceError otherwise), so every chunk of a sequence replays the same
    updates as the single run.
    """
    first = frames.start if sequence_start is None else int(sequence_start)
    if first > frames.start:
        raise SequenceError(f"the sequence starts at frame {first}, after the chunk's first "
                            f"frame {frames.start}")
    if (frames.start - first) % frames.step:
        raise SequenceError(f"frame {frames.start} is not a frame of the sequence "
                            f"{first}, {first + frames.step}, ... (step {frames.step}): "
                            f"start chunks on the sequence's frames")
    replay = [PlannedFrame(f, False) for f in range(first, frames.start, frames.step)]
    return replay + [PlannedFrame(f, True) for f in frames.frames]


def frame_name(frame: int, extension: str) -> str:
    """'0012.exr' for frame 12: Blender's #### padding (negative frames: '-012')."""
    return f"{int(frame):0{FRAME_DIGITS}d}.{extension.lstrip('.')}"


def frame_path(directory: str, stem: str, frame: int, extension: str) -> str:
    """<directory>/<stem>/<####>.<extension>: one folder per object, one file per frame."""
    return os.path.join(directory, stem, frame_name(frame, extension))


def sequence_frame_path(filepath: str, frame: int) -> str:
    """The file of frame `frame` of an image sequence one of whose files is `filepath`:
    the last run of digits in the file name is replaced by the frame, zero-padded to that
    run's width, as Blender numbers sequences ('mask_0001.png', 7 -> 'mask_0007.png').
    SequenceError when the file name has no digits."""
    folder, name = os.path.split(filepath)
    stem, extension = os.path.splitext(name)
    match = _LAST_DIGITS.search(stem)
    if match is None:
        raise SequenceError(f"image sequence file '{name}' has no frame number in its name")
    digits = match.group(1)
    number = f"{int(frame):0{len(digits)}d}"
    return os.path.join(folder, stem[:match.start()] + number + stem[match.end():] + extension)


def image_user_frame(scene_frame: int, frame_start: int, frame_offset: int,
                     frame_duration: int, cyclic: bool = False) -> int:
    """The image-sequence frame an Image User shows at `scene_frame` (Blender's
    BKE_image_user_frame_get): frame_duration 0 -> 0; otherwise
    n = scene_frame - frame_start + 1, wrapped into [1, duration] if cyclic, clamped into
    [0, duration] if not, plus frame_offset."""
    duration = int(frame_duration)
    if duration <= 0:
        return 0
    n = int(scene_frame) - int(frame_start) + 1
    if cyclic:
        n %= duration
        if n == 0:
            n = duration
    n = min(max(n, 0), duration)
    return n + int(frame_offset)


def playback_image_user(first: int, last: int):
    """(frame_start, frame_offset, frame_duration) of an Image User that shows file number F
    at scene frame F for F in [first, last] (files named by scene frame, frame_path)."""
    return int(first), int(first) - 1, int(last) - int(first) + 1


# ---------------------------------------------------------------------------------------------
# Lightmap frames: what stays fixed over a sequence is computed once


class DilationPlan:
    """core.lightmap.dilate as precomputed gathers: the texels each ring fills and the filled
    neighbours it averages depend on the mask alone, so a sequence finds them once per
    lightmap and each frame only gathers (same values as dilate up to float rounding: the
    neighbours are summed in float64 in another order).

    mask: (H, W) bool, the sampled texels; margin_px: rings, as dilate's.
    """

    _OFFSETS = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]

    def __init__(self, mask, margin_px: int):
        mask = np.asarray(mask, dtype=bool)
        height, width = mask.shape
        self.shape = (height, width)
        self.passes = []
        filled = mask.copy()
        for _ in range(int(margin_px)):
            padded = np.pad(filled, 1)
            count = sum(padded[1 + dr:1 + dr + height, 1 + dc:1 + dc + width]
                        for dr, dc in self._OFFSETS)
            grow = ~filled & (count > 0)
            if not grow.any():
                break
            rows, cols = np.nonzero(grow)
            neighbours = np.full((len(rows), 8), -1, np.int64)
            for k, (dr, dc) in enumerate(self._OFFSETS):
                r, c = rows + dr, cols + dc
                inside = (r >= 0) & (r < height) & (c >= 0) & (c < width)
                ok = np.zeros(len(rows), bool)
                ok[inside] = filled[r[inside], c[inside]]
                neighbours[ok, k] = r[ok] * width + c[ok]
            self.passes.append((rows * width + cols, neighbours))
            filled |= grow
        self.filled = filled

    def apply(self, image):
        """Dilates (H, W, C) `image` in place (texels outside the mask are overwritten) and
        returns it."""
        flat = image.reshape(self.shape[0] * self.shape[1], -1)
        for targets, neighbours in self.passes:
            valid = neighbours >= 0
            values = flat[np.where(valid, neighbours, 0)].astype(np.float64)
            values[~valid] = 0.0
            flat[targets] = (values.sum(axis=1) / valid.sum(axis=1)[:, None]).astype(flat.dtype)
        return image


# ---------------------------------------------------------------------------------------------
# The frame loop


@dataclasses.dataclass
class FrameInputs:
    """What defines the lighting of one frame: `lights` (core.lights.DesiredLight list),
    `geometry` (a hash of what a full solve depends on: a change needs a new solver), and
    `payload` (whatever the glue needs to build that solver, e.g. its ExportedScene)."""

    lights: list
    geometry: str
    payload: Any = None
    warnings: List[str] = dataclasses.field(default_factory=list)
    base_emits: bool = False  # the geometry's own faces emit (materials), lights aside


@dataclasses.dataclass
class FrameRecord:
    """What one frame cost and did. Seconds are wall clock: read (the glue's frame_set and
    light reading), update (LightSync: the solver update, or the full solve of a new solver),
    write (the glue's files). resolved: a new solver was built at this frame."""

    frame: int
    written: bool
    method: str
    read_seconds: float
    update_seconds: float
    write_seconds: float
    added: int
    removed: int
    changed: int
    lights: int
    resolved: bool
    files: List[str] = dataclasses.field(default_factory=list)
    warnings: List[str] = dataclasses.field(default_factory=list)
    elements: int = 0  # the solver's mesh after this frame's update
    links: int = 0


class SequenceRunner:
    """The sequence loop over a frame plan (see the module docstring).

    read_frame(frame) -> FrameInputs: sets the frame and reads it.
    make_solver(inputs) -> an unsolved _hirad.Solver of the frame's geometry (payload).
    write_frame(frame, solver) -> list of files written (only for PlannedFrame.write).
    method: 'ar', 'fe' or 'naive' (naive: a full re-solve at every frame, the reference).
    follow_frame(frame, solver), if given: called after every frame's update, written or
        not (what a writer keeps across frames, e.g. prepared samples, then goes through
        the same states in a chunk as in a single run).
    """

    def __init__(self, read_frame: Callable[[int], FrameInputs],
                 make_solver: Callable[[FrameInputs], Any],
                 write_frame: Callable[[int, Any], List[str]], method: str = "ar",
                 follow_frame: Optional[Callable[[int, Any], None]] = None):
        method = str(method).lower()
        if method not in METHODS:
            raise SequenceError(f"sequence method must be one of {METHODS}, got {method!r}")
        self.read_frame = read_frame
        self.make_solver = make_solver
        self.write_frame = write_frame
        self.follow_frame = follow_frame
        self.method = method
        self.solver = None
        self.sync: Optional[LightSync] = None
        self.geometry: Optional[str] = None
        self.records: List[FrameRecord] = []
        self._unlit = True

    def run(self, plan: List[PlannedFrame]) -> Iterator[FrameRecord]:
        """Yields one FrameRecord per planned frame, after that frame is done."""
        for planned in plan:
            record = self.step(planned)
            self.records.append(record)
            yield record

    def step(self, planned: PlannedFrame) -> FrameRecord:
        t0 = time.perf_counter()
        inputs = self.read_frame(planned.frame)
        t1 = time.perf_counter()
        resolved = self.solver is None or inputs.geometry != self.geometry
        if resolved:
            self.solver = self.make_solver(inputs)
            self.sync = LightSync()
            self.geometry = inputs.geometry
            self._unlit = True
        # A solution that has never seen light refined nothing, so AR or FE would spread
        # the first light over the root links only: that frame is a full solve (as the
        # first frame of a solver), later ones are incremental.
        method = "naive" if self._unlit else self.method
        result = self.sync.sync(self.solver, inputs.lights, method)
        self._unlit = self._unlit and not (inputs.base_emits or len(self.sync))
        if self.solver.stats()["input_faces"] == 0:  # lightsync's "never solved"
            self.solver.solve()  # no light at this frame: the base lighting alone
        if self.follow_frame is not None:
            self.follow_frame(planned.frame, self.solver)
        t2 = time.perf_counter()
        files = self.write_frame(planned.frame, self.solver) if planned.write else []
        t3 = time.perf_counter()
        warnings = list(inputs.warnings)
        warnings += [f"frame {planned.frame}: face {e.face}: the solver refused to {e.action} "
                     f"a {e.kind} light: {e.message}" for e in result.errors]
        stats = self.solver.stats()
        return FrameRecord(planned.frame, planned.write, method, t1 - t0, t2 - t1, t3 - t2,
                           result.added, result.removed, result.changed, len(self.sync),
                           resolved, list(files or []), warnings, int(stats["elements"]),
                           int(stats["links"]))


@dataclasses.dataclass
class SequenceSummary:
    """Totals of a run (seconds, wall clock) from its FrameRecords."""

    frames_written: int
    frames_replayed: int
    resolves: int
    read_seconds: float
    update_seconds: float
    write_seconds: float
    incremental_update_seconds: List[float]

    @classmethod
    def of(cls, records: List[FrameRecord]) -> "SequenceSummary":
        return cls(sum(r.written for r in records), sum(not r.written for r in records),
                   sum(r.resolved for r in records), sum(r.read_seconds for r in records),
                   sum(r.update_seconds for r in records),
                   sum(r.write_seconds for r in records),
                   [r.update_seconds for r in records if not r.resolved])


__all__ = ["FRAME_DIGITS", "DilationPlan", "FrameInputs", "FrameRange", "FrameRecord",
           "PlannedFrame", "SequenceError", "SequenceRunner", "SequenceSummary", "frame_name",
           "frame_path", "frame_plan", "image_user_frame", "parse_frames",
           "playback_image_user", "sequence_frame_path"]
