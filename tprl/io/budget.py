"""How much a mesh reader may build: the budget that bounds the memory of reading any file.

Every reader counts what a file would give before it allocates the arrays for it, and
refuses with a one-line :class:`~tprl.errors.MeshFormatError` (the file, the count found,
the budget, what to do) a file that would give

- more than :data:`MAX_VERTICES` vertices,
- more than :data:`MAX_TRIANGLES` triangles (polygons counted once split into fans),
- a range image (``.abs``, ``.bnt``) of more than :data:`MAX_GRID_POINTS` points,
  valid or not,
- a line longer than :data:`MAX_LINE_BYTES` in the formats read line by line (OBJ, OFF,
  the header of a PLY file), or a PLY header longer than that,
- more than :data:`MAX_VRML_BRACKETS` braces and brackets in a VRML file.

The counts come from the header where there is one (PLY's element counts, OFF's counts
line, STL's triangle count, a range image's size), and as the numbers are parsed
otherwise (OBJ, VRML, the distinct corners of an STL file): text is parsed a block of
about 1 MiB at a time, so only one block's tokens exist as Python objects at any time, and
OBJ, OFF and ascii PLY files are read a block at a time too, never held whole.  A header
that announces more than the file can hold is refused as truncated first, as before.

The budget accepts every face scan that exists with room to spare -- an FRGC range image
is a 640 x 480 grid (307,200 points), a BU-3DFE face some 30,000 to 80,000 vertices, a
high-resolution structured-light scan up to about 2 million vertices, a 1920 x 1080 range
image 2 million points -- and, with the 128 MiB limit on decompressed input
(:data:`tprl.files.MAX_DECOMPRESSED_BYTES`), keeps reading any file of up to 128 MiB
below 500 MB of memory in all, the interpreter with tprl imported (about 70 MB) included:
``tests/test_io_limits.py`` measures each reader's peak on the largest input under the cap
it accepts, between 310 and 440 MB.  A larger mesh has to be decimated, and a larger range
image cropped or subsampled, before tprl reads it; the study remeshes every face to 8,000
vertices anyway.
"""

from __future__ import annotations

from ..errors import MeshFormatError

__all__ = ["MAX_VERTICES", "MAX_TRIANGLES", "MAX_GRID_POINTS", "MAX_LINE_BYTES", "MAX_VRML_BRACKETS",
           "check_vertices", "check_triangles", "check_grid", "line_too_long"]

#: The most vertices a reader builds (float64 x y z: 72 MB).
MAX_VERTICES = 3_000_000
#: The most triangles a reader builds, polygons split into fans (int64 indices: 144 MB).
MAX_TRIANGLES = 6_000_000
#: The most points, valid or not, of a range image a reader triangulates (a full grid gives as
#: many vertices and twice as many triangles, both within the two budgets above).
MAX_GRID_POINTS = 3_000_000
#: The longest line of a text format read line by line (a face scan's are under 100 bytes), and
#: the longest PLY header.
MAX_LINE_BYTES = 2**20
#: The most braces and brackets of a VRML file (a BU-3DFE face has a few dozen; each takes an
#: entry of the table that pairs them, some 50 bytes).
MAX_VRML_BRACKETS = 1_000_000

_DECIMATE = "decimate it first (e.g. with pymeshlab or MeshLab)"


def check_vertices(path, n: int, *, found: str | None = None, line: int | None = None) -> None:
    """Refuse ``n`` vertices beyond :data:`MAX_VERTICES`; ``found`` says where the count comes from."""
    if n > MAX_VERTICES:
        raise MeshFormatError(path, f"{found or f'{n} vertices'}: more than the {MAX_VERTICES} vertices tprl reads "
                                    f"(tprl.io.budget.MAX_VERTICES); {_DECIMATE}", line=line)


def check_triangles(path, n: int, *, found: str | None = None, line: int | None = None) -> None:
    """Refuse ``n`` triangles beyond :data:`MAX_TRIANGLES`; ``found`` says where the count comes from."""
    if n > MAX_TRIANGLES:
        raise MeshFormatError(path, f"{found or f'{n} triangles'}: more than the {MAX_TRIANGLES} triangles tprl "
                                    f"reads (tprl.io.budget.MAX_TRIANGLES); {_DECIMATE}", line=line)


def check_grid(path, rows: int, cols: int) -> None:
    """Refuse a ``rows x cols`` range image of more than :data:`MAX_GRID_POINTS` points."""
    if rows * cols > MAX_GRID_POINTS:
        raise MeshFormatError(path, f"a {rows} x {cols} range image has {rows * cols} points, more than the "
                                    f"{MAX_GRID_POINTS} tprl triangulates (tprl.io.budget.MAX_GRID_POINTS); crop or "
                                    "subsample it first")


def line_too_long(path, line: int) -> MeshFormatError:
    """The error for a line longer than :data:`MAX_LINE_BYTES`."""
    return MeshFormatError(path, f"the line is longer than {MAX_LINE_BYTES} bytes (tprl.io.budget.MAX_LINE_BYTES); "
                                 "a mesh file's lines are far shorter: is it binary, or damaged?", line=line)
