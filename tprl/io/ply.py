"""Stanford PLY, in its ascii, binary_little_endian and binary_big_endian forms.

The header is parsed in full: any elements, in any order, with any scalar and
list properties.  The mesh is taken from the ``vertex`` element (properties
``x``, ``y``, ``z``, of any numeric type; others ignored) and the ``face``
element (list property ``vertex_indices`` or ``vertex_index``); every other
element is skipped.  Polygons are split into triangle fans.  An element whose
lists all have the length of its first record's (all triangles) is read in a
few numpy calls, others record by record.  An ascii file is read and parsed a
block at a time, its numbers as float64 whatever type the header declares,
keeping only the vertices and faces; a binary one is read whole and its records
viewed in place.  More vertices or triangles than :mod:`tprl.io.budget` allows
are refused before they are allocated.  The writer writes binary little endian:
double ``x y z``, ``uchar`` / ``int`` face lists.
"""

from __future__ import annotations

import functools
import logging
import struct
from collections import namedtuple

import numpy as np

from ..errors import MeshFormatError
from ..files import atomic_write, file_size, parses, read_blocks, read_bytes, show
from ..mesh import FaceMesh
from . import budget
from .budget import check_triangles, check_vertices
from .checks import GrowingArray, check_polygon_sizes, fan_triangulate, make_mesh, token_stream, writable_mesh

__all__ = ["read_ply", "write_ply"]

logger = logging.getLogger(__name__)

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2", "ushort": "u2",
    "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4",
    "double": "f8", "float64": "f8",
}
_FORMATS = {"ascii": "=", "binary_little_endian": "<", "binary_big_endian": ">"}
_FACE_LISTS = ("vertex_indices", "vertex_index")
_BATCH = 2**16  # binary records checked or gathered at a time
_VALUES = 2**17  # ascii values of a batch of records

#: props maps a property name to (value or item dtype, list length dtype or None for a scalar).
_Element = namedtuple("_Element", "name count line props")


def read_ply(path) -> FaceMesh:
    """Read a PLY file (ascii or binary, either byte order) as :func:`tprl.io.read_mesh` does.

    A malformed header, a missing ``vertex`` or ``face`` element or property,
    truncated data, a bad number, an index out of range, a NaN or infinite
    coordinate, no faces, or more vertices or triangles than
    :mod:`tprl.io.budget` allows is a MeshFormatError.
    """
    blocks = read_blocks(path)
    head = b""
    while len(head) <= budget.MAX_LINE_BYTES + 1 and (block := next(blocks, None)) is not None:
        head += block  # enough to hold the longest header, or the whole file
    fmt, elements, start = _parse_header(path, head)
    vertex = next((e for e in elements if e.name == "vertex"), None)
    face = next((e for e in elements if e.name == "face"), None)
    if vertex is None:
        raise MeshFormatError(path, "the header declares no 'vertex' element")
    missing = [c for c in "xyz" if vertex.props.get(c, (None, True))[1] is not None]
    if missing:
        raise MeshFormatError(path, f"the vertex element has no scalar property {missing[0]!r} (it has: "
                                    f"{_names(vertex.props)})", line=vertex.line)
    if face is None:
        raise MeshFormatError(path, f"the file has no faces (no 'face' element, only {vertex.count} vertices)")
    face_list = next((n for n in _FACE_LISTS if face.props.get(n, (None, None))[1] is not None), None)
    if face_list is None:
        raise MeshFormatError(path, "the face element has no list property 'vertex_indices' (it has: "
                                    f"{_names(face.props)})", line=face.line)
    if fmt == "ascii":  # read and parsed a block at a time, never held whole
        body = _AsciiBody(path, token_stream(head[start:], blocks), file_size(path) - start)
    else:
        del blocks, head
        body = _BinaryBody(path, read_bytes(path), start, fmt)
    V, faces = None, False
    for element in elements:  # only the first 'vertex' and 'face' elements are used; every element is walked
        if element.name == "vertex" and V is None:
            V = body.vertices(element)
        elif element.name == "face" and not faces:
            body.faces(element, face_list)
            faces = True
        else:
            body.skip(element)
    if body.more():
        logger.debug("%s: data after the last element ignored", path)
    counts, corners = body.indices()
    del body  # and with it a binary file's bytes, before the mesh is built
    for k, c in enumerate(counts):
        check_polygon_sizes(path, c, first=sum(len(b) for b in counts[:k]))
    F = fan_triangulate(path, counts, corners)
    return make_mesh(path, V, F, counts=counts)


def _indices(path, values: np.ndarray) -> np.ndarray:
    """Face indices (a block of them, any shape) as a flat int64 array; float ones must be whole numbers."""
    if values.dtype.kind == "f":
        flat = values.reshape(-1)
        for start in range(0, flat.size, _VALUES):
            part = flat[start:start + _VALUES]
            if not np.all(np.isfinite(part) & (part == np.round(part))):
                raise MeshFormatError(path, "face indices must be integers")
            if part.size and np.abs(part).max() >= 2**62:
                raise MeshFormatError(path, "a face index is too large")
    indices = np.array(values, dtype=np.int64)
    indices.shape = (-1,)
    return indices


def _parse_header(path, data: bytes):
    """Return (format name, elements, offset of the data)."""
    if data[:16].split(b"\n", 1)[0].rstrip() != b"ply":
        raise MeshFormatError(path, "not a PLY file: it does not begin with a 'ply' line", line=1)
    pos, lineno, fmt, elements = 0, 0, None, []
    while True:
        newline = data.find(b"\n", pos, pos + budget.MAX_LINE_BYTES + 1)
        if newline < 0 and len(data) > pos + budget.MAX_LINE_BYTES:
            raise budget.line_too_long(path, lineno + 1)
        if newline < 0:
            raise MeshFormatError(path, "the header never ends (no 'end_header' line)")
        if newline > budget.MAX_LINE_BYTES:
            raise MeshFormatError(path, f"the header is longer than {budget.MAX_LINE_BYTES} bytes "
                                        "(tprl.io.budget.MAX_LINE_BYTES): not a mesh's", line=lineno + 1)
        raw, pos, lineno = data[pos:newline].rstrip(b"\r"), newline + 1, lineno + 1
        if not raw.isascii():
            raise MeshFormatError(path, "the header holds non-ASCII bytes", line=lineno)
        raw = raw.decode()
        words = raw.split()
        if not words or lineno == 1 or words[0] in ("comment", "obj_info"):
            continue
        key = words[0]
        if key == "end_header":
            break
        if key == "format" and len(words) == 3 and words[1] in _FORMATS:
            fmt = words[1]
        elif key == "format":
            raise MeshFormatError(path, f"unknown format line {show(raw)}; expected 'format ascii|"
                                        "binary_little_endian|binary_big_endian 1.0'", line=lineno)
        elif key == "element" and len(words) == 3 and words[2].isdigit() and len(words[2]) > 18:
            raise MeshFormatError(path, f"element {show(words[1])} announces {show(words[2], 20)} records, more "
                                        "than any file holds", line=lineno)
        elif key == "element" and len(words) == 3 and words[2].isdigit():
            elements.append(_Element(words[1], int(words[2]), lineno, {}))
        elif key == "element":
            raise MeshFormatError(path, f"expected 'element <name> <count>', got {show(raw)}", line=lineno)
        elif key == "property" and not elements:
            raise MeshFormatError(path, "a property comes before any element", line=lineno)
        elif key == "property":
            name, types = words[-1], _property_types(path, words, lineno)
            if name in elements[-1].props:
                raise MeshFormatError(path, f"element {show(elements[-1].name)} declares property {show(name)} twice",
                                      line=lineno)
            elements[-1].props[name] = types
        else:
            raise MeshFormatError(path, f"unknown header keyword {show(key)}", line=lineno)
    if fmt is None:
        raise MeshFormatError(path, "the header has no 'format' line")
    return fmt, elements, pos


def _names(props) -> str:
    """The property names of an element, for messages (a short excerpt if there are many)."""
    return show(", ".join(props), 60) if props else "none"


def _property_types(path, words, lineno):
    """(value dtype, None) of 'property <type> <name>', (item dtype, length dtype) of a list."""
    if len(words) == 3 and words[1] in _TYPES:
        return np.dtype(_TYPES[words[1]]), None
    if len(words) == 5 and words[1] == "list" and words[2] in _TYPES and words[3] in _TYPES:
        if np.dtype(_TYPES[words[2]]).kind == "f":
            raise MeshFormatError(path, f"a list length cannot be of type {words[2]}", line=lineno)
        return np.dtype(_TYPES[words[3]]), np.dtype(_TYPES[words[2]])
    raise MeshFormatError(path, "expected 'property <type> <name>' or 'property list <type> <type> <name>', "
                                f"got {show(' '.join(words))}", line=lineno)


class _BinaryBody:
    """The binary data after the header, read element after element from byte ``offset`` of ``buffer``.

    An element whose lists all have the length of its first record's (all
    triangles, say) is read through strided views of the file, without a copy;
    others record by record, keeping where the wanted properties' values start.
    """

    def __init__(self, path, data: bytes, start: int, fmt: str):
        self.path, self.order, self.offset = path, _FORMATS[fmt], 0
        self.size_note = f" ({len(data)} bytes)"
        self.buffer = memoryview(data)[start:]
        self.raw = np.frombuffer(self.buffer, np.uint8)

    def more(self) -> bool:
        return self.offset < len(self.buffer)

    def vertices(self, element: _Element) -> np.ndarray:
        """``V`` (n, 3) float64 of a vertex element; more than MAX_VERTICES refused before it is allocated."""
        columns = self._columns(element, "xyz", lambda n: check_vertices(
            self.path, n, found=f"its header announces {n} vertices", line=element.line))
        V = np.empty((element.count, 3))
        for j, c in enumerate("xyz"):
            V[:, j] = columns[c](0, element.count).reshape(-1)
        return V

    def faces(self, element: _Element, name: str) -> None:
        """Read the sizes and the index values of the faces, as lists of blocks of whole faces."""
        columns = self._columns(element, (name,), lambda n: check_triangles(
            self.path, n, found=f"its header announces {n} faces", line=element.line))
        lengths, items = self._lengths[name], columns[name]
        _check_face_lists(self.path, lengths)
        if lengths.strides == (0,):  # every face of one size: its indices, a view of the file
            self.counts, self.values = [lengths], [items(0, element.count)]
            return
        self.counts, self.values = [], []
        for start in range(0, element.count, _BATCH):
            stop = min(start + _BATCH, element.count)
            self.counts.append(lengths[start:stop])
            self.values.append(items(start, stop))

    def skip(self, element: _Element) -> None:
        self._columns(element, ())

    def indices(self):
        """The faces' sizes and indices as int64, a block at a time (float ones checked: :func:`_indices`)."""
        self.values.reverse()
        return self.counts, [_indices(self.path, self.values.pop()) for _ in range(len(self.values))]

    def _columns(self, element: _Element, names, announced=None) -> dict:
        """``{name: values(start, stop)}``: the values of the properties ``names`` for records ``start`` to
        ``stop``, (stop - start, k) for a list whose records all have k items, else one after the other;
        the lengths go to ``self._lengths[name]``.  ``announced(n)`` checks the record count, once the file
        is known to hold them.

        The first record is walked; if every record has its layout (its lists their lengths: all
        triangles), the values are strided views of the file, else every record is walked.
        """
        self._lengths = {}
        if not element.props:
            return {}
        n, start = element.count, self.offset
        least = sum(self._dtype(d if c is None else c).itemsize for d, c in element.props.values())  # lists empty
        if n * least > len(self.buffer) - start:  # refused before anything is allocated for the records
            raise self._truncated(element, (len(self.buffer) - start) // least)
        if announced is not None:
            announced(n)
        found, end = self._walk(element, min(n, 1), element.props)
        size = end - start
        uniform = n <= 1
        if n > 1 and start + n * size > len(self.buffer):
            if all(c is None for _, c in element.props.values()):
                raise self._truncated(element, (len(self.buffer) - start) // size)
        elif n > 1:
            uniform = all(self._all_equal(c, at[0] - self._dtype(c).itemsize, n, size, k[0])
                          for (at, k), (_, c) in zip(found.values(), element.props.values()) if c is not None)
        if uniform:
            self.offset = start + n * size
            views = {}
            for name in names:
                (at, k), dtype = found[name], element.props[name][0]
                self._lengths[name] = np.broadcast_to(np.int64(k[0] if n else 0), (n,))
                views[name] = functools.partial(self._strided, dtype, start, at[0] if n else 0, k[0] if n else 0, size)
            return views
        found, self.offset = self._walk(element, n, names)
        views = {}
        for name in names:
            at, k = found[name]
            self._lengths[name] = k
            views[name] = functools.partial(self._gather, at, k, element.props[name][0])
        return views

    def _strided(self, dtype, start: int, at: int, k: int, size: int, first: int, stop: int) -> np.ndarray:
        """Records ``first`` to ``stop`` of a fixed layout: (stop - first, k) values of ``dtype`` from byte ``at``
        of the first record, one row every ``size`` bytes (a view of the file)."""
        return self._view(dtype, at + first * size, stop - first, k, size)

    def _view(self, dtype, offset: int, n: int, k: int, size: int) -> np.ndarray:
        """(n, k) values of ``dtype`` from byte ``offset``, one row every ``size`` bytes."""
        dtype = self._dtype(dtype)
        return np.ndarray((n, k), dtype, buffer=self.buffer, offset=offset, strides=(size, dtype.itemsize))

    def _all_equal(self, count_dtype, offset: int, n: int, size: int, k: int) -> bool:
        """Whether the list length at ``offset`` of every record is ``k``, checked a block of records at a time."""
        return all(np.all(self._view(count_dtype, offset + first * size, min(_BATCH, n - first), 1, size) == k)
                   for first in range(0, n, _BATCH))

    def _walk(self, element, n_records: int, names):
        """Where the values of each property of ``names`` start, and their number, for the first
        ``n_records`` records, found one record at a time; and the offset after them."""
        plan = [(name, self._dtype(d).itemsize, c, c is not None and self._dtype(c).itemsize, name in names)
                for name, (d, c) in element.props.items()]
        found = {name: (np.empty(n_records, dtype=np.int64), np.empty(n_records, dtype=np.int64))
                 for name in element.props if name in names}
        offset, size = self.offset, len(self.buffer)
        for record in range(n_records):
            for name, item_size, count_dtype, count_size, keep in plan:
                k = 1
                if count_dtype is not None:
                    k = self._count(offset, count_dtype)
                    if k is None and offset + count_size <= size:
                        raise MeshFormatError(self.path, f"{show(element.name)} {record}: list {show(name)} has "
                                                         "a length that is not a whole number, 0 or more")
                    if k is None:
                        raise self._truncated(element, record)
                    offset += count_size
                if keep:
                    found[name][0][record] = offset
                    found[name][1][record] = k
                offset += k * item_size
            if offset > size:
                raise self._truncated(element, record)
        return found, offset

    def _dtype(self, dtype: np.dtype) -> np.dtype:
        return dtype.newbyteorder(self.order)

    def _count(self, pos: int, count_dtype: np.dtype):
        """The list length at byte ``pos``; None past the end or if it is not a whole number >= 0."""
        code = self.order + count_dtype.char
        if pos + struct.calcsize(code) > len(self.buffer):
            return None
        (k,) = struct.unpack_from(code, self.buffer, pos)
        return int(k) if k >= 0 and k % 1 == 0 else None

    def _gather(self, starts, lengths, dtype, first: int, stop: int) -> np.ndarray:
        """The values of records ``first`` to ``stop``: ``lengths[r]`` of ``dtype`` from byte ``starts[r]``."""
        dtype = self._dtype(dtype)
        starts, lengths = starts[first:stop], lengths[first:stop]
        item = np.arange(lengths.sum(), dtype=np.int64) - np.repeat(np.cumsum(lengths) - lengths, lengths)
        at = np.repeat(starts, lengths) + item * dtype.itemsize
        return np.ascontiguousarray(self.raw[at[:, None] + np.arange(dtype.itemsize)]).view(dtype).reshape(-1)

    def _truncated(self, element, record):
        return MeshFormatError(self.path, f"truncated: the file{self.size_note} ends inside record {record} of "
                                          f"element {show(element.name)} ({element.count} announced)")


class _AsciiBody:
    """The ascii data after the header: its numbers, parsed a block at a time as the elements need them.

    The numbers are read as float64, whatever type the header declares.  Records of an
    element whose lists all have the length of its first record's are read a batch at a time,
    others one by one; values no element needs are counted, not kept.  The numbers end at the
    first token that is not one (an error only if an element needs it).  What is kept: the
    vertices, and the faces' sizes and indices (int64; float ones checked once every element
    is read, as :func:`_indices` does).
    """

    def __init__(self, path, blocks, size: int):
        self.path, self.blocks, self.size = path, blocks, size  # (bytes split, tokens) a block at a time
        self.values, self.at, self.left = np.empty(0), 0, size  # parsed values, the next one, bytes not split
        self.dropped = 0  # values parsed before self.values[0]
        self.bad_token, self.ended = None, False
        self.element_start = 0
        self.counts, self.corners = _FaceSizes(), GrowingArray(np.int64)
        self.not_whole = self.too_large = False

    def more(self) -> bool:
        return self.at < len(self.values) or (not self.ended and self._fill(1) > 0)

    def vertices(self, element: _Element) -> np.ndarray:
        V = np.zeros((0, 3))

        def announced(n):  # the file may hold them: check them, then make room
            nonlocal V
            check_vertices(self.path, n, found=f"its header announces {n} vertices", line=element.line)
            V = np.empty((n, 3))

        def keep(name, first, values, _):
            V[first:first + len(values), "xyz".index(name)] = values.reshape(-1)

        self._records(element, "xyz", announced, keep)
        return V

    def faces(self, element: _Element, name: str) -> None:
        self._records(element, (name,), lambda n: check_triangles(
            self.path, n, found=f"its header announces {n} faces", line=element.line), self._keep_faces,
            triangles=True)

    def indices(self):
        """The faces' sizes and indices (each as a list of one array)."""
        if self.not_whole:
            raise MeshFormatError(self.path, "face indices must be integers")
        if self.too_large:
            raise MeshFormatError(self.path, "a face index is too large")
        return [self.counts.array()], [self.corners.array()]

    def skip(self, element: _Element) -> None:
        self._records(element, (), None, None)

    def _keep_faces(self, _, first, values, lengths) -> None:
        values = values.reshape(-1)
        self.not_whole = self.not_whole or not np.all(np.isfinite(values) & (values == np.round(values)))
        self.too_large = self.too_large or bool(values.size and np.abs(values).max() >= 2**62)
        self.counts.extend(lengths)
        if not (self.not_whole or self.too_large):  # else an error once every element is read
            self.corners.extend(values.astype(np.int64))

    def _records(self, element: _Element, names, announced, keep, triangles: bool = False) -> None:
        """Read the records of ``element``, handing the values of the properties ``names`` to
        ``keep(name, first record, values, lengths)`` a batch of records at a time: values (b, k) for a
        batch whose lists all have k items, else (k,) for one record.  With ``triangles``, the lists are
        faces, refused beyond MAX_TRIANGLES triangles."""
        if not element.props:
            return
        self.element_start = self.dropped + self.at
        if element.count * len(element.props) > self._at_most():  # refused before anything is allocated
            raise self._truncated(element, 0)
        try:
            self._read_records(element, names, announced, keep, triangles)
        except MeshFormatError:
            if element.count * len(element.props) <= self._total():
                raise
            # the numbers could not hold the records even with every list empty: that is said first
            raise self._truncated(element, 0) from None

    def _read_records(self, element: _Element, names, announced, keep, triangles: bool) -> None:
        n, props = element.count, list(element.props.items())
        if announced is not None:
            announced(n)
        made, record = 0, 0
        while record < n:
            layout = self._first_layout(props)  # the list lengths of the next record, if it can be read
            size = layout is not None and sum(layout.get(name, 0) + 1 for name, _ in props)
            values = None
            if layout is not None and size <= _VALUES:
                b = min(n - record, max(1, _VALUES // size))
                values = self._take(b * size)
            fits = 0
            if values is not None:
                table, fits, column, columns = values.reshape(b, size), b, 0, {}
                for name, (_, c) in props:
                    if c is not None:
                        wrong = np.flatnonzero(table[:, column] != layout[name])
                        fits = min(fits, int(wrong[0]) if wrong.size else b)
                        columns[name], column = slice(column + 1, column + 1 + layout[name]), column + 1 + layout[name]
                    else:
                        columns[name], column = slice(column, column + 1), column + 1
                self.at -= (b - fits) * size  # the records from the first of another layout are read again
            if fits == 0:  # the next record alone, value by value
                made += self._walk_one(element, record, props, names, keep, triangles, made)
                record += 1
                continue
            for name in names:
                k = columns[name].stop - columns[name].start
                if triangles:
                    made += fits * (k - 2)
                    self._check_triangles(made)
                keep(name, record, table[:fits, columns[name]], np.full(fits, k, dtype=np.int64))
            record += fits

    def _first_layout(self, props):
        """The list lengths of the record that starts at the next value, if they can be read, else None."""
        offset, layout = 0, {}
        for name, (_, c) in props:
            if c is not None:
                if self._fill(offset + 1) < offset + 1:
                    return None
                k = self.values[self.at + offset]
                if not (k >= 0 and k % 1 == 0) or k > _VALUES:
                    return None
                layout[name] = int(k)
                offset += 1 + int(k)
            else:
                offset += 1
        return layout

    def _walk_one(self, element, record: int, props, names, keep, triangles: bool, made: int) -> int:
        """Read one record, value by value; the triangles its wanted list makes."""
        new = 0
        for name, (_, c) in props:
            k = 1
            if c is not None:
                if self._fill(1) < 1:
                    raise self._truncated(element, record)
                k = self.values[self.at]
                if not (k >= 0 and k % 1 == 0):
                    raise MeshFormatError(self.path, f"{show(element.name)} {record}: list {show(name)} has "
                                                     "a length that is not a whole number, 0 or more")
                k = int(k)
                self.at += 1
            if name not in names:
                if not self._skip(k):
                    raise self._truncated(element, record)
                continue
            if k > self._at_most():
                raise self._truncated(element, record)
            if triangles:
                new = k - 2
                self._check_triangles(made + new)
            values = self._take(k)
            if values is None:
                raise self._truncated(element, record)
            keep(name, record, values, np.full(1, k, dtype=np.int64))
        return new

    def _check_triangles(self, made: int) -> None:
        check_triangles(self.path, made, found=f"its faces split into more than {made - 1} triangles")

    def _fill(self, k: int) -> int:
        """Parse blocks until ``k`` values are ready from ``at`` or the numbers end; how many are ready."""
        parts, ready = [self.values[self.at:]], len(self.values) - self.at
        while ready < k and not self.ended:
            block = next(self.blocks, None)
            if block is None:
                self.ended = True
                break
            done, tokens = block
            self.left = self.size - done
            try:
                new = np.array(tokens, dtype=np.float64)
            except ValueError:
                bad = next(j for j, t in enumerate(tokens) if not parses(float, t))
                new, self.bad_token, self.ended = np.array(tokens[:bad], dtype=np.float64), tokens[bad], True
            parts.append(new)
            ready += len(new)
        if len(parts) > 1:
            self.dropped += self.at
            self.values, self.at = np.concatenate(parts), 0
        return ready

    def _take(self, k: int):
        """The next ``k`` values (a view, valid until the next call), or None if the numbers end first."""
        if self._fill(k) < k:
            return None
        self.at += k
        return self.values[self.at - k:self.at]

    def _skip(self, k: int) -> bool:
        """Pass over the next ``k`` values without keeping them; False if the numbers end first."""
        while k > 0:
            ready = self._fill(1)
            if ready == 0:
                return False
            step = min(k, ready)
            self.at += step
            k -= step
        return True

    def _at_most(self) -> int:
        """The most values left: those parsed, and one per two bytes not parsed yet."""
        return len(self.values) - self.at + (0 if self.ended else (self.left + 1) // 2)

    def _total(self) -> int:
        """The numbers from the start of the element to their end (all parsed, and forgotten, to know)."""
        total = self.dropped + self.at - self.element_start
        while (ready := self._fill(1)) > 0:
            total += ready
            self.at += ready
        return total

    def _truncated(self, element, record: int):
        """The error for numbers that end within ``record``, or within the first record that the numbers
        left cannot hold even with every list empty, if that comes first."""
        total = self._total()
        if element.count * len(element.props) > total:
            record = total // len(element.props)
        if self.bad_token is not None:
            return MeshFormatError(self.path, f"element {show(element.name)}: {show(self.bad_token)} is not a number")
        return MeshFormatError(self.path, f"truncated: the file ends inside record {record} of "
                                          f"element {show(element.name)} ({element.count} announced)")


class _FaceSizes:
    """The sizes of faces read a few at a time: nothing kept while every face is a triangle."""

    def __init__(self):
        self.triangles, self.sizes = 0, None

    def extend(self, lengths: np.ndarray) -> None:
        if self.sizes is None and np.all(lengths == 3):
            self.triangles += len(lengths)
            return
        if self.sizes is None:
            self.sizes = GrowingArray(np.int32)
            self.sizes.extend(np.full(self.triangles, 3, dtype=np.int32))
        self.sizes.extend(lengths)

    def array(self) -> np.ndarray:
        if self.sizes is None:
            return np.broadcast_to(np.int64(3), (self.triangles,))
        return self.sizes.array()


def _check_face_lists(path, lengths) -> None:
    """Refuse faces of these list lengths that split into more than MAX_TRIANGLES triangles."""
    n = int(np.sum(lengths, dtype=np.int64)) - 2 * len(lengths)
    check_triangles(path, n, found=f"its {len(lengths)} faces split into {n} triangles")


def write_ply(path, mesh: FaceMesh) -> None:
    """Write ``mesh`` as binary little-endian PLY (``double x y z``, ``list uchar int vertex_indices``), atomically."""
    mesh = writable_mesh(path, mesh)
    if mesh.n_vertices > np.iinfo(np.int32).max:
        raise MeshFormatError(path, f"{mesh.name}: {mesh.n_vertices} vertices do not fit the int indices of PLY")
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment written by tprl\n"
        f"element vertex {mesh.n_vertices}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {mesh.n_faces}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    faces = np.empty(mesh.n_faces, dtype=[("count", "u1"), ("indices", "<i4", (3,))])
    faces["count"] = 3
    faces["indices"] = mesh.F
    with atomic_write(path) as file:
        file.write(header.encode("ascii"))
        file.write(mesh.V.astype("<f8").tobytes())
        file.write(faces.tobytes())
