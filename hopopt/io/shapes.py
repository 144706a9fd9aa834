"""Shape-model readers and writers: trimesh formats, PDS plate files and Gaskell ICQ grids.

Formats read by :func:`read_shape` (and so by :meth:`hopopt.Body.from_file`):

* OBJ (by extension): read here, line by line (``v``, ``f`` with ``i``, ``i/t``, ``i//n`` or
  ``i/t/n`` tokens, polygons fanned into triangles, negative indices relative to the last vertex);
  other OBJ statements (``vn``, ``vt``, ``o``, ``g``, ``usemtl``, ...) are ignored.
* PLY, STL, OFF, GLB/GLTF (by extension): through trimesh.
* PDS "v/f" plate text (``.tab``, ``.txt``, ...): ``v x y z`` lines, then ``f i j k`` lines,
  indices 1-based (0-based files are recognised by a 0 index).
* PDS numbered plate text (``.tab``, ``.plt``, ``.ver``, ...): a line ``nv`` (or ``nv nf``), ``nv``
  lines ``id x y z``, a line ``nf`` (absent with the ``nv nf`` header), ``nf`` lines ``id i j k``
  (indices are vertex ids, 1-based).
* Gaskell implicitly connected quadrilateral (ICQ) grids (``.icq``, ``.tab``, ...): a line ``Q``,
  then ``6 (Q+1)^2`` lines ``x y z`` (vertex v(I, J, F) with I fastest, then J, then face F = 1..6,
  see the PDS document ``icqmodel.asc`` of HAY-A-AMICA-5-ITOKAWASHAPE-V1.0). Each quadrilateral
  v(I,J), v(I,J+1), v(I+1,J+1), v(I+1,J) is split into two triangles (``6 Q^2 2`` facets) and the
  ``12 Q + 4`` seam vertices that the format stores twice or three times are merged by their grid
  labels, so the result is closed with ``6 Q^2 + 2`` vertices.

Files with any other extension are text files whose format is sniffed from the first data lines.
Units are those of the file; :meth:`hopopt.Body.from_file` converts and checks them.

Text files are decoded as UTF-8, or as Latin-1 when they are not UTF-8 (e.g. an accented name in
a comment), never by guessing. Malformed content raises :class:`ShapeFormatError` naming the file
and, for text formats, the line: a vertex line without three numbers, a non-finite (NaN/inf)
coordinate, a facet with fewer than three indices or an index that is not an integer or out of range.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import numpy as np
import trimesh

log = logging.getLogger(__name__)

#: extensions read by trimesh
TRIMESH_EXTENSIONS = (".ply", ".stl", ".off", ".glb", ".gltf")
#: extensions read by this module's line-by-line OBJ reader
OBJ_EXTENSIONS = (".obj",)

ACCEPTED_FORMATS = (
    "OBJ/PLY/STL/OFF/GLB (read by trimesh); PDS plate text files (.tab/.txt/.dat/.plt/.ver) with "
    "'v x y z' / 'f i j k' lines (1-based) or numbered plates (nv, then 'id x y z' lines, nf, then "
    "'id i j k' lines); Gaskell ICQ grids (.icq/.tab: Q, then 6*(Q+1)^2 'x y z' lines)")

# ICQ cube faces F = 1..6 (index 0..5): point on the cube [-1, 1]^3 of grid label (I, J), with
# u = 2 I / Q - 1 and w = 2 J / Q - 1, as (fixed axis, its sign, axis of u, sign, axis of w, sign).
# Derived from the seam table of the PDS ICQ document (e.g. v(I,0,2) = v(I,Q,1)) and checked against
# the SBMT export of the Gaskell Itokawa Q=64 model: face 1 is +z, 2 is -y, 3 -x, 4 +y, 5 +x, 6 -z.
_ICQ_FACES = (
    (2, +1, 0, +1, 1, -1),
    (1, -1, 0, +1, 2, -1),
    (0, -1, 1, -1, 2, -1),
    (1, +1, 0, -1, 2, -1),
    (0, +1, 1, +1, 2, -1),
    (2, -1, 0, +1, 1, +1),
)


class ShapeFormatError(ValueError):
    """A shape file that cannot be parsed (unknown format or malformed content)."""


# --------------------------------------------------------------------------------------------- reading
def read_shape(path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangular faces of a shape file.

    Parameters
    ----------
    path : str or Path
        Any format listed in :data:`ACCEPTED_FORMATS` (see the module docstring).

    Returns
    -------
    vertices : (nv, 3) float
        In the file's units.
    faces : (nf, 3) int64
        0-based vertex indices, in the file's orientation.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ShapeFormatError
        (a ``ValueError``) for an unknown format or a malformed file; the message names the file.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"shape model {str(path)!r} does not exist")
    ext = path.suffix.lower()
    if ext in TRIMESH_EXTENSIONS:
        vertices, faces = _read_trimesh(path)
        _check_finite(vertices, path, None)
        return vertices, faces
    lines, linenos = _data_lines(path)
    if ext in OBJ_EXTENSIONS:
        try:
            return _parse_vf(lines, path, linenos, obj=True)
        except ShapeFormatError:
            raise
        except (ValueError, IndexError) as exc:
            raise ShapeFormatError(f"{path}: malformed OBJ file ({exc})") from None
    kind = _sniff(lines)
    if kind is None:
        first = lines[0] if lines else "<empty file>"
        raise ShapeFormatError(
            f"{path}: unrecognised shape-model format (extension {ext or '<none>'!r}, first data line "
            f"{first[:60]!r}). Accepted formats: {ACCEPTED_FORMATS}")
    log.debug("%s: reading as %s", path, kind)
    reader = {"vf": _parse_vf, "plate": _parse_plate, "icq": _parse_icq}[kind]
    try:
        vertices, faces = reader(lines, path, linenos)
    except ShapeFormatError:
        raise
    except (ValueError, IndexError) as exc:
        raise ShapeFormatError(f"{path}: malformed {kind} shape file ({exc})") from None
    return vertices, faces


def _read_trimesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types on malformed files
        raise ShapeFormatError(f"{path}: trimesh could not read it as {path.suffix} ({exc})") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ShapeFormatError(f"{path}: no triangle facets found in this {path.suffix} file. "
                               f"Accepted formats: {ACCEPTED_FORMATS}")
    if path.suffix.lower() == ".stl":  # STL stores each facet's corners separately: share them
        mesh.merge_vertices()
    return np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64)


def _read_text(path: Path) -> str:
    """The file's text: UTF-8 (a BOM is dropped), else Latin-1 (every byte is a character), never guessed."""
    raw = path.read_bytes()
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        log.info("%s: not UTF-8 (byte 0x%02x on line %d); reading it as Latin-1", path, raw[exc.start], line)
        return raw.decode("latin-1")


def _data_lines(path: Path) -> tuple[list[str], list[int]]:
    """Non-empty, non-comment lines (stripped) and their 1-based line numbers in the file."""
    kept = [(n, s) for n, line in enumerate(_read_text(path).splitlines(), 1)
            if (s := line.strip()) and s[0] not in "#;/"]
    return [s for _, s in kept], [n for n, _ in kept]


def _token_counts(rows: list[str]) -> np.ndarray:
    """Number of whitespace-separated tokens of each row (vectorised: ~10 ms for 50k rows)."""
    buf = np.frombuffer(("\n".join(rows) + "\n").encode("utf-8", "replace"), dtype=np.uint8)
    space = (buf == 32) | (buf == 9) | (buf == 10) | (buf == 13) | (buf == 11) | (buf == 12)
    starts = ~space & np.concatenate(([True], space[:-1]))
    row = np.cumsum(buf == 10) - (buf == 10)  # row index of every byte (a newline belongs to its row)
    return np.bincount(row[starts], minlength=len(rows))[:len(rows)]


def _check_finite(vertices: np.ndarray, path: Path, linenos) -> None:
    """ShapeFormatError naming the first vertex (and its line) with a NaN or infinite coordinate."""
    finite = np.isfinite(vertices).all(axis=1)
    if finite.all():
        return
    k = int(np.argmin(finite))
    where = f", line {linenos[k]}" if linenos is not None else ""
    raise ShapeFormatError(f"{path}{where}: vertex {k + 1} has non-finite coordinates {vertices[k].tolist()} "
                           f"({int((~finite).sum())} such vertices); fix or remove them in the shape model")


def _is_int(token: str) -> bool:
    try:
        int(token)
    except ValueError:
        return False
    return True


def _sniff(lines: list[str]) -> str | None:
    """'vf', 'plate', 'icq' or None from the first data lines."""
    if not lines:
        return None
    first = lines[0].split()
    if first[0].lower() in ("v", "f"):
        return "vf"
    if len(lines) < 2 or not all(_is_int(t) for t in first):
        return None
    second = lines[1].split()
    if len(first) == 1 and len(second) == 3:
        q = int(first[0])
        if q >= 1 and len(lines) - 1 == 6 * (q + 1) ** 2:
            return "icq"
    if len(first) in (1, 2) and len(second) in (3, 4):
        return "plate"
    return None


def _fromstring(rows: list[str]) -> np.ndarray | None:
    """All numbers of ``rows`` as one flat float array, or None if any token is not a number."""
    if not rows:
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", DeprecationWarning)  # older NumPy warns on unparsable text
            return np.fromstring(" ".join(rows), sep=" ")
    except (ValueError, DeprecationWarning):
        return None


def _floats(rows: list[str], ncols: int, what: str, path: Path, linenos=None) -> np.ndarray:
    """(len(rows), ncols) floats from the first ``ncols`` numbers of each row; a row with fewer numbers,
    a token that is not a number or a non-finite value raises ShapeFormatError naming its line."""
    flat = _fromstring(rows)  # fast path: every row holds exactly ncols numbers
    a = None
    if flat is not None and flat.size == len(rows) * ncols:
        if (_token_counts(rows) == ncols).all():
            a = flat.reshape(-1, ncols)
    if a is None:
        tokens = [r.split()[:ncols] for r in rows]
        for k, t in enumerate(tokens):
            if len(t) < ncols:
                where = f", line {linenos[k]}" if linenos is not None else f", {what} line {k + 1}"
                raise ShapeFormatError(f"{path}{where}: {what} line {rows[k]!r} holds {len(t)} of the {ncols} "
                                       "numbers it needs (is the file truncated?)")
        try:
            a = np.array(tokens, dtype=float)
        except ValueError:
            try:  # Fortran exponents (1.0D+02)
                a = np.array([[x.replace("D", "E").replace("d", "e") for x in t] for t in tokens], dtype=float)
            except ValueError:
                for k, t in enumerate(tokens):
                    try:
                        [float(x.replace("D", "E").replace("d", "e")) for x in t]
                    except ValueError:
                        where = f", line {linenos[k]}" if linenos is not None else f", {what} line {k + 1}"
                        raise ShapeFormatError(f"{path}{where}: {what} line {rows[k]!r} does not hold {ncols} "
                                               "numbers") from None
                raise  # pragma: no cover - one row must have failed
    if what.endswith("vertex"):
        _check_finite(a, path, linenos)
    return a


def _triangulate(polys: list[list[int]]) -> np.ndarray:
    """Triangles (n, 3) from polygons given as index lists (fan triangulation of n-gons)."""
    tris = []
    for p in polys:
        for k in range(1, len(p) - 1):
            tris.append((p[0], p[k], p[k + 1]))
    return np.array(tris, dtype=np.int64).reshape(-1, 3)


def _check_indices(faces: np.ndarray, nv: int, path: Path) -> np.ndarray:
    if len(faces) == 0:
        raise ShapeFormatError(f"{path}: no facets")
    if faces.min() < 0 or faces.max() >= nv:
        raise ShapeFormatError(f"{path}: facet vertex indices span {faces.min()}..{faces.max()} (0-based) "
                               f"but there are {nv} vertices")
    return faces


def _parse_vf(lines: list[str], path: Path, linenos=None, obj: bool = False) -> tuple[np.ndarray, np.ndarray]:
    if linenos is None:
        linenos = list(range(1, len(lines) + 1))
    vsel = [k for k, s in enumerate(lines) if s[0] in "vV" and s[1:2].isspace()]
    fsel = [k for k, s in enumerate(lines) if s[0] in "fF" and s[1:2].isspace()]
    vrows = [lines[k][1:] for k in vsel]
    frows = [lines[k][1:] for k in fsel]
    vlines = [linenos[k] for k in vsel]
    flines = [linenos[k] for k in fsel]
    if not vrows:
        raise ShapeFormatError(f"{path}: no 'v x y z' vertex lines, so not a readable shape model. "
                               f"Accepted formats: {ACCEPTED_FORMATS}")
    vertices = _floats(vrows, 3, "vertex", path, vlines)
    if not frows:
        raise ShapeFormatError(f"{path}: no 'f i j k' facet lines after the {len(vrows)} vertices (is the file "
                               "truncated?)")
    faces = None
    flat = _fromstring(frows) if "/" not in frows[0] else None
    if flat is not None and flat.size == 3 * len(frows) and np.all(flat == np.round(flat)) and flat.min() >= 0:
        if (_token_counts(frows) == 3).all():
            faces = flat.astype(np.int64).reshape(-1, 3)
    zero_based = False
    if faces is None:  # polygons, 'f i/t/n' tokens, negative (relative) indices or malformed lines
        polys = []
        nverts_before = np.searchsorted(np.asarray(vlines), np.asarray(flines)) if obj else None
        for k, r in enumerate(frows):
            toks = r.split()
            if len(toks) < 3:
                raise ShapeFormatError(f"{path}, line {flines[k]}: facet line 'f{r}' has {len(toks)} vertex "
                                       "indices, a facet needs at least 3 (is the file truncated?)")
            try:
                idx = [int(t.split("/")[0]) for t in toks]
            except ValueError:
                raise ShapeFormatError(f"{path}, line {flines[k]}: facet line 'f{r}' holds a vertex index that is "
                                       "not an integer") from None
            if obj:  # OBJ: 1-based, negative = relative to the vertices defined so far
                nb = int(nverts_before[k])
                if any(i == 0 for i in idx):
                    raise ShapeFormatError(f"{path}, line {flines[k]}: OBJ vertex indices start at 1 (negative: "
                                           f"relative), got 0 in 'f{r}'")
                idx = [i - 1 if i > 0 else nb + i for i in idx]
            polys.append(idx)
        faces = _triangulate(polys)
        zero_based = obj
    if not zero_based:
        if len(faces) and faces.min() > 0:
            faces = faces - 1  # 1-based (the PDS and OBJ convention)
        elif obj:
            raise ShapeFormatError(f"{path}: OBJ vertex indices start at 1, this file has a 0 index")
        else:
            log.info("%s: a facet index is 0; reading the file as 0-based", path)
    return vertices, _check_indices(faces, len(vertices), path)


def _parse_plate(lines: list[str], path: Path, linenos=None) -> tuple[np.ndarray, np.ndarray]:
    head = lines[0].split()
    nv = int(head[0])
    vrows = lines[1:1 + nv]
    if len(vrows) < nv:
        raise ShapeFormatError(f"{path}: header says {nv} vertices but the file has {len(vrows)} more lines")
    if len(head) == 2:
        nf, start = int(head[1]), 1 + nv
    else:
        if len(lines) <= 1 + nv:
            raise ShapeFormatError(f"{path}: no plate count line after the {nv} vertex lines")
        count = lines[1 + nv].split()
        if len(count) != 1 or not _is_int(count[0]):
            raise ShapeFormatError(f"{path}: expected the plate count after {nv} vertex lines, got {lines[1 + nv]!r}")
        nf, start = int(count[0]), 2 + nv
    frows = lines[start:start + nf]
    if len(frows) < nf:
        raise ShapeFormatError(f"{path}: the file announces {nf} plates but holds {len(frows)} plate lines")
    ncols_v = len(vrows[0].split())
    v = _floats(vrows, ncols_v, "plate vertex", path, None if linenos is None else linenos[1:1 + nv])
    _check_finite(v, path, None if linenos is None else linenos[1:1 + nv])
    if ncols_v == 4:
        ids, vertices = v[:, 0].astype(np.int64), v[:, 1:]
    elif ncols_v == 3:
        ids, vertices = np.arange(1, nv + 1), v
    else:
        raise ShapeFormatError(f"{path}: vertex lines must be 'id x y z' or 'x y z', got {vrows[0]!r}")
    ncols_f = len(frows[0].split())
    p = np.array([r.split()[:ncols_f] for r in frows], dtype=np.int64)
    if ncols_f == 4:
        p = p[:, 1:]
    elif ncols_f != 3:
        raise ShapeFormatError(f"{path}: plate lines must be 'id i j k' or 'i j k', got {frows[0]!r}")
    # plates refer to vertex ids: map them to rows
    if np.array_equal(ids, np.arange(1, nv + 1)):
        faces = p - 1
    elif np.array_equal(ids, np.arange(nv)):
        faces = p
    else:
        order = np.argsort(ids)
        pos = np.searchsorted(ids[order], p)
        pos = np.clip(pos, 0, nv - 1)
        if not np.all(ids[order][pos] == p):
            raise ShapeFormatError(f"{path}: plates refer to vertex ids that are not in the vertex list")
        faces = order[pos]
    return vertices, _check_indices(faces, nv, path)


def icq_cube_grid(q: int) -> np.ndarray:
    """Grid points of the ICQ labelling on the cube [-1, 1]^3.

    Parameters
    ----------
    q : int
        Grid resolution Q (Q x Q quadrilaterals per cube face).

    Returns
    -------
    (6, Q+1, Q+1, 3) float
        ``grid[F-1, J, I]`` is the cube point of label v(I, J, F); seam labels that the ICQ
        document declares equal hold equal points. Map it radially (e.g. normalise to the unit
        sphere) to get the vertices of an ICQ model.
    """
    q = int(q)
    if q < 1:
        raise ValueError(f"q must be an integer >= 1, got {q!r}")
    lattice = _icq_lattice(q)
    return lattice.astype(float) / q


def _icq_lattice(q: int) -> np.ndarray:
    """(6, q+1, q+1, 3) int: 2 * label points on the cube [-q, q]^3 (exact seam equality)."""
    i = np.arange(q + 1)
    u = 2 * i[None, :] - q  # varies with I (last axis)
    w = 2 * i[:, None] - q  # varies with J
    out = np.zeros((6, q + 1, q + 1, 3), dtype=np.int64)
    for f, (fa, fs, ua, us, wa, ws) in enumerate(_ICQ_FACES):
        out[f, :, :, fa] = fs * q
        out[f, :, :, ua] = us * u
        out[f, :, :, wa] = ws * w
    return out


def icq_to_mesh(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh of an ICQ vertex grid.

    Parameters
    ----------
    grid : (6, Q+1, Q+1, 3) float
        ``grid[F-1, J, I]`` = v(I, J, F) as read from an ICQ file.

    Returns
    -------
    vertices : (6 Q^2 + 2, 3) float
        Seam duplicates merged (the first occurrence is kept).
    faces : (12 Q^2, 3) int64
        Quadrilateral v(I,J), v(I,J+1), v(I+1,J+1), v(I+1,J) split into (v(I,J), v(I,J+1), v(I+1,J+1))
        and (v(I,J), v(I+1,J+1), v(I+1,J)); outward for the Gaskell convention.
    """
    grid = np.asarray(grid, dtype=float)
    if grid.ndim != 4 or grid.shape[0] != 6 or grid.shape[1] != grid.shape[2] or grid.shape[3] != 3:
        raise ValueError(f"grid must have shape (6, Q+1, Q+1, 3), got {grid.shape}")
    q = grid.shape[1] - 1
    n = q + 1
    labels = _icq_lattice(q).reshape(-1, 3)
    _, first, inverse = np.unique(labels, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    # renumber the unique vertices in order of first occurrence in the file
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    index = rank[inverse]  # labelled vertex -> merged vertex
    flat = grid.reshape(-1, 3)
    vertices = flat[first[order]]
    seam_gap = float(np.abs(flat - vertices[index]).max())
    scale = float(np.abs(flat).max()) or 1.0
    if seam_gap > 1e-6 * scale:
        log.warning("ICQ grid: seam vertices stored more than once differ by up to %.3g (file units); "
                    "the first occurrence is used", seam_gap)
    lab = np.arange(6 * n * n).reshape(6, n, n)  # [F, J, I]
    a = lab[:, :-1, :-1]  # v(I, J)
    b = lab[:, 1:, :-1]  # v(I, J+1)
    c = lab[:, 1:, 1:]  # v(I+1, J+1)
    d = lab[:, :-1, 1:]  # v(I+1, J)
    tris = np.stack([np.stack([a, b, c], -1), np.stack([a, c, d], -1)], axis=3)  # (6, q, q, 2, 3)
    faces = index[tris.reshape(-1, 3)]
    return vertices, faces.astype(np.int64)


def _parse_icq(lines: list[str], path: Path, linenos=None) -> tuple[np.ndarray, np.ndarray]:
    q = int(lines[0].split()[0])
    if q < 1:
        raise ShapeFormatError(f"{path}: ICQ resolution Q must be >= 1, got {q}")
    n = q + 1
    need = 6 * n * n
    rows = lines[1:]
    if len(rows) != need:
        raise ShapeFormatError(f"{path}: an ICQ file with Q={q} holds 6*(Q+1)^2 = {need} vertex lines, "
                               f"this one {len(rows)}")
    grid = _floats(rows, 3, "ICQ vertex", path, None if linenos is None else linenos[1:]).reshape(6, n, n, 3)
    return icq_to_mesh(grid)


# --------------------------------------------------------------------------------------------- writing
def _fmt(x: float) -> str:
    return f"{x:.12g}"


def write_shape(path, vertices, faces, fmt: str | None = None) -> Path:
    """Write a triangle mesh.

    Parameters
    ----------
    path : str or Path
    vertices : (nv, 3) float
    faces : (nf, 3) int
        0-based.
    fmt : {"obj", "tab", "plate", "ply", "stl", "off"}, optional
        ``"tab"``: PDS ``v``/``f`` lines (1-based); ``"plate"``: PDS numbered plates (``nv``,
        ``id x y z``, ``nf``, ``id i j k``, 1-based). Default from the extension (``.tab`` -> "tab").

    Returns
    -------
    Path
    """
    path = Path(path)
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ValueError(f"vertices must be (nv, 3) and faces (nf, 3), got {v.shape} and {f.shape}")
    fmt = (fmt or path.suffix.lstrip(".")).lower()
    if fmt in ("obj", "tab"):
        lines = [f"v {_fmt(x)} {_fmt(y)} {_fmt(z)}" for x, y, z in v]
        lines += [f"f {i} {j} {k}" for i, j, k in f + 1]
    elif fmt == "plate":
        lines = [str(len(v))]
        lines += [f"{n} {_fmt(x)} {_fmt(y)} {_fmt(z)}" for n, (x, y, z) in enumerate(v, 1)]
        lines += [str(len(f))]
        lines += [f"{n} {i} {j} {k}" for n, (i, j, k) in enumerate(f + 1, 1)]
    elif fmt in ("ply", "stl", "off"):
        trimesh.Trimesh(v, f, process=False).export(path, file_type=fmt)
        return path
    else:
        raise ValueError(f"fmt={fmt!r}: use 'obj', 'tab', 'plate', 'ply', 'stl' or 'off'")
    path.write_text("\n".join(lines) + "\n")
    return path


def write_icq(path, grid) -> Path:
    """Write an ICQ vertex grid (6, Q+1, Q+1, 3), ``grid[F-1, J, I]`` = v(I, J, F), in Gaskell's format."""
    path = Path(path)
    grid = np.asarray(grid, dtype=float)
    if grid.ndim != 4 or grid.shape[0] != 6 or grid.shape[1] != grid.shape[2] or grid.shape[3] != 3:
        raise ValueError(f"grid must have shape (6, Q+1, Q+1, 3), got {grid.shape}")
    q = grid.shape[1] - 1
    lines = [str(q)] + [f"{_fmt(x)} {_fmt(y)} {_fmt(z)}" for x, y, z in grid.reshape(-1, 3)]
    path.write_text("\n".join(lines) + "\n")
    return path
