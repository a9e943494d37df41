"""Built-in split stages: distance-transform watershed with notch cuts, and none.

One pass over the outer contours of the mask gives every connected component's bounding
box and pixel area; a component can hold touching particles only if it is elongated or
fills its box poorly (``candidate``: aspect ratio > 1.15 or fill < 0.70; a digital disc
has aspect 1 and fill pi / 4, two touching disks at any angle have aspect >= 1.24 or
fill <= 0.64), or if its outline has two notches (convexity defects of at least 1 px: a
small particle at the corner of a large one's box passes the box test; these get the
notch cut of step 4 only: the ragged outline of a particle barely above the noise has
notches, and its distance transform spurious necks). All candidates are cut together, in
one pass (:func:`split_components`; no per-component Python loop but for the rare notch
cut) over one small array into which they are packed side by side (:func:`_pack_pixels`: on a
crowded field the crop of their union is the whole frame, and its distance transform,
maxima, component and basin images cost 26 bytes a pixel; packed, 0.2 of the frame):

1. the exact Euclidean distance transform ``D`` of the component;
2. its regional maxima (plateaus count once) seed a watershed of ``-D``, run only on the
   components with two maxima or more, packed side by side into one small array;
3. neighbouring basins are merged in order of decreasing saddle height ``s`` (the
   highest ``min(D)`` across their common boundary) unless the neck is real: two
   basins with peaks ``p_lo <= p_hi`` stay apart only when ``p_lo - s >= h_px``
   (depth) **and** ``s <= neck_ratio * p_lo`` (scale-aware: the neck is narrower than
   a fraction of the smaller inscribed radius);
4. each resulting part whose outline still has two notches is cut along the chord
   between them when the chord is a neck of round pieces (:func:`notch_cuts`);
5. with the filtered image (``cores``), large components are cut again at the grey-level
   cores of their particles when that makes at least three round pieces and more than the
   shape split's (:func:`core_split`: dense islands of packed spheres, whose mask is one
   solid blob without a distance maximum per sphere).

For two touching disks of radius r the saddle is the half-width of the neck (near 0
for a point contact, about 0.9 r when blur and threshold fill the contact); for the
spurious maxima of pixelisation on a single round or elongated particle the saddle
lies within a few tenths of a pixel of the peak, so they are merged.

Why step 4: when the PSF is a good share of the smaller particle (0.2-0.25 d) or the
partners are unequal (down to 1 : 5), blur and threshold fill the contact so far that
the smaller particle has no distance maximum of its own, or one 0.1-0.4 px above the
saddle (measured on the independent scenes of ``tests/_truth_fields.py``: most of the
merged pairs behind a recall of 0.89). The outline keeps the contact as two notches as
deep as a good share of the smaller particle's inscribed radius ``r``. A cut is made
when both notches are at least ``notch * r`` deep, the chord's half-length is at most
1.75 r and both pieces are round (solidity >= 0.85). A round, elongated or textured
particle has no such notch pair; holes and texture inside a particle do not enter (the
outer outline only); an irregular or crumpled particle's pieces are not round; a
satellite sunk by half its diameter into a sphere leaves a neck of two of its own
pieces' inscribed radii and stays with the sphere.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from katimage.registry import param, register
from katimage.segment.geometry import hollow_holes
from katimage.segment.stages import SplitStage

__all__ = ["Watershed", "NoSplit", "candidate", "core_split", "exact_distance", "split_components"]


def candidate(area_px, bbox_w_px, bbox_h_px) -> np.ndarray:
    """(n,) bool: components that may hold several touching particles (see module notes)."""
    w, h, a = (np.asarray(v, np.float64) for v in (bbox_w_px, bbox_h_px, area_px))
    aspect = np.maximum(w, h) / np.maximum(np.minimum(w, h), 1.0)
    return (aspect > 1.15) | (a < 0.70 * w * h)


def _saddles(basins: np.ndarray, dist: np.ndarray, connectivity: int):
    """Edges (u, v, s) between neighbouring basins: s = max over their boundary of min(D)."""
    steps = ((0, 1), (1, 0)) if connectivity == 1 else ((0, 1), (1, 0), (1, 1), (1, -1))
    H, W = basins.shape
    us, vs, ss = [], [], []
    for dy, dx in steps:
        ya, yb = slice(0, H - dy), slice(dy, H)
        xa, xb = (slice(0, W - dx), slice(dx, W)) if dx >= 0 else (slice(-dx, W), slice(0, W + dx))
        a, b = basins[ya, xa], basins[yb, xb]
        m = (a != b) & (a > 0) & (b > 0)
        if m.any():
            us.append(np.minimum(a[m], b[m]))
            vs.append(np.maximum(a[m], b[m]))
            ss.append(np.minimum(dist[ya, xa][m], dist[yb, xb][m]))
    if not us:
        return np.zeros((0, 2), np.int64), np.zeros(0)
    u, v, s = np.concatenate(us), np.concatenate(vs), np.concatenate(ss)
    key = u.astype(np.int64) * (int(basins.max()) + 1) + v
    order = np.lexsort((-s, key))
    first = np.r_[True, key[order][1:] != key[order][:-1]]
    sel = order[first]  # highest saddle of each pair
    return np.c_[u[sel], v[sel]], s[sel]



def exact_distance(mask: np.ndarray) -> np.ndarray:
    """Euclidean distance of each ``mask`` pixel to the nearest background pixel, bit-reproducible.

    ``cv2.distanceTransform`` with ``DIST_MASK_PRECISE`` is the exact Euclidean transform, so
    every squared distance is a whole number; its float32 results, however, differ in the last
    bits with the number of OpenCV threads (up to 4e-6 px measured), which flips borderline
    necks of touching pairs between runs, tiles and executors. Rounding the squared distance to
    its integer restores the exact value, the same on every run.
    """
    d = cv2.distanceTransform(np.asarray(mask).view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    np.multiply(d, d, out=d)  # in place: the same float32 operations, no temporaries
    np.rint(d, out=d)
    return np.sqrt(d, out=d)


def _neighbour_offsets(width: int, connectivity: int) -> np.ndarray:
    """(4,) or (8,) intp: flat offsets of the neighbours of a pixel in a C-ordered image ``width`` wide.

    In the order of ``skimage.morphology._util._offsets_to_raveled_neighbors`` (by distance
    from the centre, stable: the 4-neighbours up, left, right, down, then the diagonals),
    the order in which the priority flood pushes a pixel's neighbours (its ties depend on
    it). Computed here: importing ``skimage.morphology`` costs 0.3-0.45 s (``scipy.spatial``).
    """
    w = int(width)
    four = [-w, -1, 1, w]
    return np.array(four if connectivity == 1 else four + [-w - 1, -w + 1, w - 1, w + 1], dtype=np.intp)


def _flood(neg_dist: np.ndarray, markers: np.ndarray, mask: np.ndarray, connectivity: int) -> None:
    """``skimage.segmentation.watershed(neg_dist, markers, mask=mask, connectivity=connectivity)``, in place in ``markers``.

    ``neg_dist`` (h, w) float64, ``markers`` (h, w) int32 (0 outside ``mask``), ``mask``
    (h, w) bool with a background frame (every pixel of ``mask`` has its neighbours in the
    array, and h, w >= 3). The public function makes float64, int8 and padded copies of all
    three (22 bytes a pixel); this calls the same priority flood of scikit-image on the
    arrays themselves, with the neighbour offsets of :func:`_neighbour_offsets`. The flood
    depends only on the values, the neighbourhood and the raster order of the markers,
    which the missing pad leaves as they are: the same labels (test
    ``tests/test_split_packing.py``). Falls back on the public function when scikit-image's
    internals are not those of 0.21-0.26.
    """
    try:
        from skimage.segmentation._watershed_cy import watershed_raveled
    except ImportError:  # pragma: no cover - another scikit-image layout
        watershed_raveled = None
    if not (neg_dist.flags.c_contiguous and markers.flags.c_contiguous and mask.flags.c_contiguous):
        raise ValueError("_flood needs C-contiguous arrays: it floods markers in place through a flat view")
    if watershed_raveled is not None:
        neighbours = _neighbour_offsets(neg_dist.shape[1], connectivity)
        strides = np.array(neg_dist.strides, dtype=np.intp) // neg_dist.itemsize
        try:
            watershed_raveled(neg_dist.reshape(-1), np.flatnonzero(markers), neighbours,
                              mask.view(np.int8).reshape(-1), strides, 0.0, markers.reshape(-1), False)
            return
        except (TypeError, ValueError):  # pragma: no cover - another signature
            pass
    from skimage.segmentation import watershed

    markers[...] = watershed(neg_dist, markers, mask=mask, connectivity=connectivity)


def _regional_maxima(dist: np.ndarray, own: np.ndarray) -> np.ndarray:
    """(h, w) bool: the pixels of ``own`` on a regional maximum of ``dist`` (8-connected plateaus).

    ``skimage.morphology.local_maxima(dist, footprint=np.ones((3, 3)), allow_borders=True) & own``
    for ``dist`` > 0 on ``own`` and ``own`` with a background frame, without importing
    ``skimage.morphology`` (0.3-0.45 s, for ``scipy.spatial``). A pixel that is the largest
    of its 3 x 3 neighbourhood is a candidate (few: a plateau's pixels); 8-adjacent
    candidates have equal values, so each 8-connected piece of candidates lies on one
    plateau. A piece is the whole plateau, hence a maximum, unless one of its pixels has an
    8-neighbour of its value that is no candidate (the rest of the plateau, which has a
    higher neighbour). The pieces are found among the candidates only (no full-frame
    labelling).
    """
    dist = np.ascontiguousarray(dist, np.float32)
    cand = (dist >= cv2.dilate(dist, np.ones((3, 3), np.uint8))) & own
    idx = np.flatnonzero(cand)
    if idx.size < 2:
        return cand
    W = dist.shape[1]
    flat_d, flat_c = dist.reshape(-1), cand.reshape(-1)
    val = flat_d[idx]
    bad = np.zeros(idx.size, bool)
    us, vs = [], []
    for off in (1, W - 1, W, W + 1):  # the frame keeps idx +- off inside the array
        for o in (off, -off):
            nb = idx + o
            same = flat_d[nb] == val
            bad |= same & ~flat_c[nb]
        nb = idx + off
        k = np.minimum(np.searchsorted(idx, nb), idx.size - 1)
        hit = idx[k] == nb
        us.append(np.flatnonzero(hit))
        vs.append(k[hit])
    u, v = np.concatenate(us), np.concatenate(vs)
    root = np.arange(idx.size)
    while u.size:  # minimum label over each piece: propagate along the edges, then jump
        low = np.minimum(root[u], root[v])
        new = root.copy()
        np.minimum.at(new, u, low)
        np.minimum.at(new, v, low)
        new = new[new]
        if np.array_equal(new, root):
            break
        root = new
    drop = np.zeros(idx.size, bool)
    drop[root[bad]] = True
    cand.reshape(-1)[idx[drop[root]]] = False
    return cand


def _take_neighbours(flat: np.ndarray, idx: np.ndarray, width: int) -> None:
    """Give the pixels ``idx`` of the raveled label image ``flat`` (0 there) the label of a 4-neighbour, in place.

    Repeated until every pixel reachable through labelled pixels has a label; the
    directions are tried in a fixed order (up, down, left, right), so the result does not
    depend on anything but the input. The image must have a background frame (no wrap).
    """
    while idx.size:
        left = idx
        for off in (-width, width, -1, 1):
            if left.size == 0:
                break
            nb = flat[left + off]
            take = nb > 0
            flat[left[take]] = nb[take]
            left = left[~take]
        if left.size == idx.size:
            break  # no labelled pixel within reach
        idx = left


def _shelf_pack(sizes) -> tuple[list, tuple[int, int]]:
    """Top-left corners of boxes ``(h, w)`` packed in shelves, 1 px apart and 1 px from the border.

    Returns the corners (in the order given) and the shape of the packed array. Boxes are
    placed tallest first, left to right, in shelves about as wide as the packed array is tall.
    """
    if not sizes:
        return [], (2, 2)
    h = np.array([s[0] for s in sizes])
    w = np.array([s[1] for s in sizes])
    width = int(max(w.max() + 2, np.sqrt(float(np.sum((h + 1) * (w + 1)))) * 1.1))
    pos = [None] * len(sizes)
    y, x, shelf = 1, 1, 0
    for k in np.argsort(-h, kind="stable").tolist():
        if x + w[k] + 1 > width:
            y, x, shelf = y + shelf + 1, 1, 0
        pos[k] = (y, x)
        x += int(w[k]) + 1
        shelf = max(shelf, int(h[k]))
    return pos, (y + shelf + 1, width)


def _component_pixels(labels: np.ndarray, ids: np.ndarray, rects: np.ndarray, n_labels: int):
    """``(idx, j)``: the flat index in ``labels`` of every pixel of the components ``ids``
    (raster order) and the position in ``ids`` of its component, int32 (int64 for arrays of
    2**31 pixels or more); the part of the packing (:func:`_pack_pixels`) that reads ``labels``."""
    W = labels.shape[1]
    pick = np.zeros(n_labels + 1, bool)
    pick[ids] = True
    idt = np.int32 if labels.size < 2**31 else np.int64  # int32 indices: half the memory
    y_end = int((rects[:, 1] + rects[:, 3]).max())
    idx = np.concatenate([np.flatnonzero(pick[labels[r:min(r + 256, y_end)]]).astype(idt) + idt(r * W)
                          for r in range(max(int(rects[:, 1].min()) - 1, 0), y_end, 256)])  # strips: no frame-sized temporary
    del pick
    row = np.zeros(n_labels + 1, idt)
    row[ids] = np.arange(ids.size)
    return idx, row[labels.reshape(-1)[idx]]


def _pack_pixels(idx: np.ndarray, j: np.ndarray, shape: tuple, rects: np.ndarray, connectivity: int):
    """The components of :func:`_component_pixels`, packed side by side into one small array.

    From their pixels and the shape of the labels alone: the caller lets the frame's labels
    (4 bytes a pixel) go first.

    Parameters
    ----------
    idx, j : (p,) int ndarray
        :func:`_component_pixels`: each component pixel's flat index in the (M, N) labels and
        its component's position in ``rects``.
    shape : (int, int)
        ``(M, N)``.
    rects : (k, 4) int ndarray
        Each component's bounding box ``x, y, w, h`` (``cv2.boundingRect`` of its outer contour).
    connectivity : {1, 2}

    Returns
    -------
    own : (h, w) bool ndarray
        The components, each translated to a place of :func:`_shelf_pack` (1-px gaps,
        1-px background frame).
    comp : (h, w) int32 ndarray
        The components numbered 1..k as ``cv2.connectedComponents`` numbers them on the crop
        of their union with a 1-px frame (2 x 2 blocks in raster order for 8-connected
        components, pixels in raster order for 4-connected ones): the priority flood breaks
        ties in the order of the packing of :func:`split_components`, which follows it.
    idx, pidx : (p,) int32 (int64 for arrays of 2**31 pixels or more) ndarray
        Flat index of each component pixel in ``labels`` and in ``own``.

    Notes
    -----
    A component's pixels are connected and its other neighbours are background, so in
    the packed array each component has the same neighbourhood as in ``labels``: its
    distance transform, maxima and outline are the same, translated by an even number of
    rows and columns (so that 2 x 2 blocks, and the order in which
    ``cv2.connectedComponents`` numbers maxima, stay those of the crop). So is its flood,
    but for ties between markers of equal height: scikit-image pushes every marker pixel at
    the same age, so their order follows its heap's layout, which the other components of
    the array change (measured: two packings instead of one moved 20 pixels between basins
    on a crowded 1024 x 1088 field, 30 % covered). The packing is therefore one array in a fixed
    order; ``tests/test_split_packing.py`` checks it against the crop on three scenes. One
    vectorised scatter, no per-component copy.
    """
    H, W = shape
    idt = idx.dtype.type
    oy, ox = int(rects[:, 1].min()) - 1, int(rects[:, 0].min()) - 1  # corner of the crop with a frame
    yy, xx = np.divmod(idx, idt(W))
    step = 2 if connectivity == 2 else 1
    kdt = np.int32 if ((H - oy) // step + 1) * (W // step + 2) < 2**31 else np.int64
    key = (yy - oy).astype(kdt, copy=False)  # the 2 x 2 block (8-connected) in raster order, in place
    key //= step
    key *= W // step + 2
    t = xx - ox
    t //= step
    key += t
    del t
    k = rects.shape[0]
    first = np.full(k, np.iinfo(kdt).max, kdt)
    np.minimum.at(first, j, key)
    del key
    rank = np.empty(k, np.int32)
    rank[np.argsort(first, kind="stable")] = np.arange(1, k + 1, dtype=np.int32)
    pos, shape = _shelf_pack([(int(r[3]) + 1, int(r[2]) + 1) for r in rects.tolist()])  # room for the parity
    pos = np.asarray(pos, np.int64).reshape(-1, 2)
    ty, tx = rects[:, 1] - oy, rects[:, 0] - ox  # the box corner in the crop
    pos += (np.c_[ty, tx] - pos) % 2  # same parity as in the crop
    if shape[0] * shape[1] >= 2**31:
        yy, xx = yy.astype(np.int64), xx.astype(np.int64)
    dy = (pos[:, 0] - rects[:, 1]).astype(yy.dtype)
    dx = (pos[:, 1] - rects[:, 0]).astype(yy.dtype)
    yy += dy[j]  # pidx, in place in yy
    yy *= yy.dtype.type(shape[1])
    xx += dx[j]
    yy += xx
    pidx = yy
    del yy, xx
    own = np.zeros(shape, bool)
    own.reshape(-1)[pidx] = True
    comp = np.zeros(shape, np.int32)
    comp.reshape(-1)[pidx] = rank[j]
    return own, comp, idx, pidx


def _moved_pixels(comp: np.ndarray, pick: np.ndarray, shift_y: np.ndarray, shift_x: np.ndarray, width_to: int,
                  rows: int = 64):
    """Flat indices ``(idx, pidx)`` of the pixels of the picked components of ``comp``, before and after a shift.

    Parameters
    ----------
    comp : (h, w) int ndarray
        Component labels.
    pick : (n,) bool ndarray
        Components to move, by label.
    shift_y, shift_x : (n,) int ndarray
        Shift of each component [px].
    width_to : int
        Width of the array the pixels move into.
    rows : int, optional
        Rows of ``comp`` per strip.

    Yields
    ------
    idx, pidx : (p,) int64 ndarray
        One strip of rows at a time (bounded temporaries): flat index of each pixel in
        ``comp`` and in the array it moves into, in raster order.
    """
    W = comp.shape[1]
    for r0 in range(0, comp.shape[0], rows):
        blk = comp[r0:r0 + rows]
        idx = np.flatnonzero(pick[blk])
        if idx.size == 0:
            continue
        j = blk.reshape(-1)[idx]
        y, x = np.divmod(idx, W)
        y += r0
        y += shift_y[j]
        y *= width_to
        x += shift_x[j]
        y += x
        idx += r0 * W
        yield idx, y


def split_components(own: np.ndarray, h_px: float, neck_ratio: float, connectivity: int = 2,
                     notch: float = 0.0, *, comp: np.ndarray | None = None) -> np.ndarray:
    """Cut every component of ``own`` at its real necks, in one pass over the whole array.

    Parameters
    ----------
    own : (h, w) bool ndarray
        The components to cut (any number), with at least a 1-px background frame.
    h_px : float
        Minimum depth ``p_lo - s`` of a neck [px].
    neck_ratio : float
        Maximum ``s / p_lo`` of a neck.
    connectivity : {1, 2}
    notch : float
        Minimum notch depth / inscribed radius of the smaller piece of a cut between two
        notches of the outline (:func:`notch_cuts`; 0 = distance-transform necks only).
    comp : (h, w) int32 ndarray, optional
        The components of ``own`` numbered 1..k (default: ``cv2.connectedComponents`` of
        ``own``); the flood packs them in this order (:func:`_pack_pixels` gives the order of the
        crop they came from).

    Returns
    -------
    parts : (h, w) int32 ndarray
        1..k inside ``own`` (0 outside); each part lies in one component.

    Notes
    -----
    Components are separated by background, so the distance transform, the regional
    maxima, the marker watershed (restricted to ``own``) and the saddles of the whole
    array are those of each component on its own: the result is the per-component cut,
    without a Python loop over components.
    """
    dist = exact_distance(own)
    peaks = _regional_maxima(dist, own)
    # 16-bit marker labels where the peak pixels (at least one a marker) are fewer than 2**16:
    # the same labels, half the bytes (peak memory)
    ltype = cv2.CV_16U if cv2.countNonZero(peaks.view(np.uint8)) < 65535 else cv2.CV_32S
    nm, markers = cv2.connectedComponents(peaks.view(np.uint8), connectivity=8, ltype=ltype)
    nm -= 1
    # only components with two maxima or more need a flood; the others are one part each
    if comp is None:
        n_comp, comp = cv2.connectedComponents(own.view(np.uint8), connectivity=8 if connectivity == 2 else 4,
                                               ltype=cv2.CV_32S)
    else:
        n_comp = int(comp.max(initial=0)) + 1
    comp_of_marker = np.zeros(nm + 1, np.int64)
    comp_of_marker[markers[peaks]] = comp[peaks]
    per_comp = np.bincount(comp_of_marker[1:], minlength=n_comp)
    multi = per_comp >= 2
    multi[0] = False
    if not multi.any():
        parts = comp
        if notch > 0:
            notch_cuts(parts, notch)
        return parts
    single = np.flatnonzero(~multi[1:]) + 1  # components left whole get labels above the markers'
    lut_c = np.zeros(n_comp, np.int32)
    lut_c[single] = nm + 1 + np.arange(single.size, dtype=np.int32)
    nm_all = nm + single.size
    height = np.zeros(nm_all + 1)
    np.maximum.at(height, markers[peaks], dist[peaks])  # peak pixels only (markers are the peaks)
    del peaks
    # the components to flood, packed side by side (1-px gaps) into one small array, in
    # shelves (the flood's tie-breaks follow this order); -D in float64 and the markers,
    # flooded in place (no copies of them)
    ids = np.flatnonzero(multi)
    sl = ndimage.find_objects(comp)
    boxes = [sl[i - 1] for i in ids]
    pos, packed_shape = _shelf_pack([(b[0].stop - b[0].start, b[1].stop - b[1].start) for b in boxes])
    # the components' pixels scattered by the shift of each (no per-component copies), in row strips
    shift_y, shift_x = np.zeros(n_comp, np.int64), np.zeros(n_comp, np.int64)
    shift_y[ids] = [y - b[0].start for (y, _), b in zip(pos, boxes)]
    shift_x[ids] = [x - b[1].start for (_, x), b in zip(pos, boxes)]
    own_p = np.zeros(packed_shape, bool)
    dist_p = np.zeros(packed_shape, np.float64)
    for idx, pidx in _moved_pixels(comp, multi, shift_y, shift_x, packed_shape[1]):
        own_p.reshape(-1)[pidx] = True
        dist_p.reshape(-1)[pidx] = dist.reshape(-1)[idx]
    del dist  # before the markers are moved: never both pairs at once (peak memory)
    mark_p = np.zeros(packed_shape, np.int32)
    for idx, pidx in _moved_pixels(comp, multi, shift_y, shift_x, packed_shape[1]):
        mark_p.reshape(-1)[pidx] = markers.reshape(-1)[idx]
    del markers
    np.negative(dist_p, out=dist_p)  # the flood descends -D (negation is exact, undone below)
    _flood(dist_p, mark_p, own_p, connectivity)
    np.negative(dist_p, out=dist_p)
    del own_p
    edges, sad = _saddles(mark_p, dist_p, connectivity)  # whole components have no neighbours
    del dist_p
    basins = lut_c[comp]
    for idx, pidx in _moved_pixels(comp, multi, shift_y, shift_x, packed_shape[1]):
        basins.reshape(-1)[idx] = mark_p.reshape(-1)[pidx]
    del comp, mark_p
    parent = np.arange(nm_all + 1)

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for (u, v), s in sorted(zip(edges.tolist(), sad.tolist()), key=lambda e: -e[1]):
        ru, rv = root(u), root(v)
        if ru == rv:
            continue
        lo, hi = (ru, rv) if height[ru] <= height[rv] else (rv, ru)
        if height[lo] - s >= h_px and s <= neck_ratio * height[lo]:
            continue  # a real neck: keep both
        parent[lo] = hi
    roots = np.array([root(i) for i in range(nm_all + 1)])
    _, lut = np.unique(roots[1:], return_inverse=True)
    lut = np.r_[0, lut + 1].astype(np.int32)
    parts = lut[basins]
    if notch > 0:
        notch_cuts(parts, notch)
    return parts


#: defects of the outline shallower than this are pixelisation, not notches [px]
_MIN_NOTCH_PX = 1.0
#: the smaller piece of a notch cut must hold a disc of this radius [px] (4 px across)
_MIN_PIECE_R_PX = 2.0
#: the smaller piece's inscribed radius is at least this share of the larger piece's (pairs down
#: to 1 : 5 in diameter; the chord lowers the small piece's radius, hence below 0.2)
_MIN_PIECE_RATIO = 0.15
#: a notch cut's half-length is at most this many inscribed radii of the smaller piece
_MAX_NECK = 1.75
#: both pieces of a notch cut are round: area / convex hull area at least this (an irregular
#: or crumpled particle, whose outline has deep notches of its own, is not cut into pieces)
_MIN_PIECE_SOLIDITY = 0.85


def _solidity(m: np.ndarray) -> float:
    """Area / convex hull area of the pixel-centre outline of the uint8 region ``m`` (one piece)."""
    cs, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    c = max(cs, key=len)
    hull = cv2.contourArea(cv2.convexHull(c))
    return cv2.contourArea(c) / hull if hull > 0 else 1.0


def _notches(m: np.ndarray, k: int = 8):
    """(far points (j, 2) int, depths (j,) px) of the ``k`` deepest defects of the outline of ``m``.

    None, None when the outline has fewer than two defects of at least ``_MIN_NOTCH_PX``.
    """
    cs, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not cs:
        return None, None
    return _contour_notches(max(cs, key=len), k)


def _contour_notches(c: np.ndarray, k: int):
    """:func:`_notches` of one (n, 1, 2) int32 contour."""
    if len(c) < 4:
        return None, None
    try:
        de = cv2.convexityDefects(c, cv2.convexHull(c, returnPoints=False))
    except cv2.error:  # a self-touching outline (one-pixel isthmus): no reliable hull order
        return None, None
    if de is None:
        return None, None
    de = de.reshape(-1, 4)
    de = de[de[:, 3] >= int(_MIN_NOTCH_PX * 256)]
    if len(de) < 2:
        return None, None
    de = de[np.argsort(-de[:, 3], kind="stable")[:k]]
    return c.reshape(-1, 2)[de[:, 2]], de[:, 3] / 256.0


def _best_notch_cut(m: np.ndarray, notch: float):
    """(h, w) int32 pieces 1, 2 of ``m`` (uint8 crop with a background frame) cut between two notches, or None.

    Every pair of notches is tried; a cut (the 4-connected chord between their deepest points,
    which separates 8-connected pieces) is valid when the chord lies inside ``m``, the smaller
    piece holds a disc of radius ``r >= _MIN_PIECE_R_PX``, both notches are at least
    ``notch * r`` deep, the chord's half-length is at most ``_MAX_NECK * r``, and both pieces
    are round (solidity at least ``_MIN_PIECE_SOLIDITY``). Of the
    valid cuts the one with the shortest chord per notch depth is kept. The chord's pixels
    go to a neighbouring piece.
    """
    pts, dep = _notches(m)
    if pts is None:
        return None
    best, best_score = None, np.inf
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            a, b = (int(pts[i, 0]), int(pts[i, 1])), (int(pts[j, 0]), int(pts[j, 1]))
            length = float(np.hypot(a[0] - b[0], a[1] - b[1]))
            score = length / (dep[i] + dep[j])
            if score >= best_score or length / 2 > _MAX_NECK * min(dep[i], dep[j]) / notch:
                continue  # cannot beat the best, or cannot pass the depth and neck tests together
            line = np.zeros_like(m)
            cv2.line(line, a, b, 1, 1, cv2.LINE_4)
            on = line.view(bool)
            if np.count_nonzero(m[on]) < 0.9 * np.count_nonzero(on):
                continue  # the chord leaves the particle: not a neck
            cut = m.copy()
            cut[on] = 0
            n, lab, st, _ = cv2.connectedComponentsWithStats(cut, connectivity=8, ltype=cv2.CV_32S)
            if n < 3:
                continue
            area = st[:, cv2.CC_STAT_AREA].copy()
            area[0] = 0
            two = np.argsort(-area, kind="stable")[:2]
            if min(_solidity((lab == t).view(np.uint8)) for t in two) < _MIN_PIECE_SOLIDITY:
                continue
            small = int(two[1])  # the smaller piece holds the smaller inscribed disc
            x, y, w, h = (int(v) for v in st[small, :4])
            r = float(exact_distance(np.pad(lab[y:y + h, x:x + w] == small, 1)).max())
            if r < _MIN_PIECE_R_PX or min(dep[i], dep[j]) < notch * r or length / 2 > _MAX_NECK * r:
                continue
            big = int(two[0])
            x, y, w, h = (int(v) for v in st[big, :4])
            if r < _MIN_PIECE_RATIO * float(exact_distance(np.pad(lab[y:y + h, x:x + w] == big, 1)).max()):
                continue  # a sliver of a larger particle: smaller than the 1 : 5 partners cut
            best_score = score
            best = np.where(lab == two[0], 1, np.where(lab == two[1], 2, 0)).astype(np.int32)
    if best is None:
        return None
    rest = np.flatnonzero((best == 0) & (m > 0))
    if rest.size:  # chord and slivers: to a neighbouring piece
        _take_neighbours(best.reshape(-1), rest, best.shape[1])
    return best


def notch_cuts(parts: np.ndarray, notch: float, max_cuts: int = 16) -> None:
    """Cut the parts of ``parts`` between notches of their outline, in place (see :func:`_best_notch_cut`).

    A touching pair whose contact blur and threshold have filled leaves no neck in the
    distance transform (the smaller particle has no maximum of its own, or one a few
    tenths of a pixel above the saddle), but its outline keeps two notches, as deep as a
    good share of the smaller particle's radius. A round, elongated or textured particle
    has none deeper than a pixel or two of its outline; a satellite fused into a sphere
    leaves shallow notches on a wide neck. Each piece is examined again (clusters of three
    or more).
    """
    sl = ndimage.find_objects(parts)
    nxt = int(parts.max(initial=0)) + 1
    H, W = parts.shape
    for k, s in enumerate(sl, start=1):
        if s is None:
            continue
        h, w = s[0].stop - s[0].start, s[1].stop - s[1].start
        if h < 2 * _MIN_PIECE_R_PX * 2 and w < 2 * _MIN_PIECE_R_PX * 2:
            continue
        y0, x0 = max(s[0].start - 1, 0), max(s[1].start - 1, 0)
        y1, x1 = min(s[0].stop + 1, H), min(s[1].stop + 1, W)
        win = parts[y0:y1, x0:x1]
        own = win == k
        todo, pieces, n_cut = [own.view(np.uint8)], [], 0
        while todo:
            m = todo.pop()
            cut = _best_notch_cut(m, notch) if n_cut < max_cuts else None
            if cut is None:
                pieces.append(m)
                continue
            n_cut += 1
            todo += [(cut == 1).view(np.uint8), (cut == 2).view(np.uint8)]
        for m in pieces[1:]:
            win[m.view(bool)] = nxt
            nxt += 1


#: core levels tried, as shares of the way from the threshold to a component's extreme grey level
_CORE_LEVELS = (0.5, 0.7, 0.85)
#: components this many times the median part area or more are searched for cores
_CORE_MIN_AREA = 3.0
#: a core piece is round: inscribed radius / equivalent radius at least this (a disc 1, a
#: hexagonal cell of a packed island 0.95, half a disc 0.71)
_CORE_MIN_FILL = 0.8
#: a core (the seed of a piece) is round: inscribed radius / equivalent radius at least this
_CORE_MIN_FILL_CORE = 0.7
#: a part of the shape split whose box is this square and which fills this share of it is taken
#: for a disc without measuring it (a digital disc: aspect 1, fill pi / 4 = 0.785; a packed island
#: of 7 spheres: 0.70-0.73, of 3: 0.63): components made only of such parts are not searched
_CORE_BOX_ASPECT = 1.1
_CORE_BOX_FILL = 0.74
#: a part of the shape split that is a disc (inscribed / equivalent radius, solidity at least these)
#: is one particle: the core cut leaves it whole (a textured sphere's patches flood into sectors
#: that pass the piece tests: a quarter disc has 0.83)
_CORE_DISC_FILL = 0.9
_CORE_DISC_SOLIDITY = 0.95
#: a core piece holds a disc of this radius [px] (6 px across)
_CORE_MIN_R_PX = 3.0
#: a core cut makes at least this many round pieces: islands hold many spheres, while a pair is
#: the shape split's (necks, notches), and a textured particle's bright patches can flood into
#: one round main piece and a roundish wedge of its rim (AMPIS Sc4Tile 008-004)
_CORE_MIN_PIECES = 3
#: the round pieces of a core cut are nearly equal spheres: a piece larger than this x their median
#: area, or smaller than its inverse squared (a sphere cut by the frame), counts as a failed piece.
#: A textured particle's patches flood into one large piece and wedges of its rim (the crowded
#: benchmark field: 7 particles cut so without this rule)
_CORE_SIZE_SPREAD = 2.0
#: share of a component's area allowed in core pieces that fail the roundness tests (pieces
#: of an island's ragged rim, or of spheres whose cores merged: left as they are)
_CORE_MAX_BAD = 0.25


def _roundness(pieces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(area [px], inscribed radius [px], solidity) of each label of ``pieces`` ((h, w) int), by label.

    Labels without pixels get 0, 0, 0. The inscribed radius is the largest exact distance of a
    pixel to the outside of its piece (:func:`exact_distance`), the solidity that of
    :func:`_solidity`.
    """
    k = int(pieces.max(initial=0)) + 1
    area, r_in, sol = np.zeros(k, np.int64), np.zeros(k), np.zeros(k)
    for v, sl in enumerate(ndimage.find_objects(pieces), start=1):
        if sl is None:
            continue
        pm = np.pad(pieces[sl] == v, 1)
        area[v] = np.count_nonzero(pm)
        r_in[v] = float(exact_distance(pm).max())
        sol[v] = _solidity(pm.view(np.uint8))
    return area, r_in, sol


def _piece_checks(pieces: np.ndarray) -> tuple[list, np.ndarray]:
    """(labels of the pieces of ``pieces`` that are not round particles, area of each label [px]).

    A piece is a particle when it is round (solidity >= ``_MIN_PIECE_SOLIDITY``, inscribed /
    equivalent radius >= ``_CORE_MIN_FILL``), holds a disc of ``_CORE_MIN_R_PX`` and an inscribed
    radius at least ``_MIN_PIECE_RATIO`` of the largest piece's (the 1 : 5 rule of the notch cut).
    """
    area, r_in, sol = _roundness(pieces)
    bad = (area > 0) & ((r_in < _CORE_MIN_R_PX) | (r_in < _CORE_MIN_FILL * np.sqrt(area / np.pi))
                        | (sol < _MIN_PIECE_SOLIDITY) | (r_in < _MIN_PIECE_RATIO * r_in.max(initial=0.0)))
    return np.flatnonzero(bad).tolist(), area


def _discs(shape_parts: np.ndarray) -> list:
    """Labels of the parts of ``shape_parts`` ((h, w) int, 0 outside) that are round discs (one particle each).

    A disc: inscribed / equivalent radius at least ``_CORE_DISC_FILL`` and solidity at least
    ``_CORE_DISC_SOLIDITY``. A piece of an island of several spheres, or a pair, is neither.
    """
    area, r_in, sol = _roundness(shape_parts)
    disc = (area > 0) & (r_in >= _CORE_DISC_FILL * np.sqrt(area / np.pi)) & (sol >= _CORE_DISC_SOLIDITY)
    return np.flatnonzero(disc).tolist()


def _dense_ranks(a: np.ndarray) -> np.ndarray:
    """``np.unique(a, return_inverse=True)[1]`` of non-negative integers, shaped as ``a``, int32:
    each value's rank among the values present, from a look-up table (no sort, no int64 copy:
    the core pass runs it on components as large as the frame)."""
    present = np.flatnonzero(np.bincount(a.reshape(-1)))
    lut = np.zeros(int(present[-1]) + 1 if present.size else 1, np.int32)
    lut[present] = np.arange(present.size, dtype=np.int32)
    return lut[a]


def _core_pieces(own: np.ndarray, g: np.ndarray, shape_parts: np.ndarray, n_shape: int,
                 connectivity: int) -> np.ndarray | None:
    """Pieces (h, w) int32 of one component cut at its intensity cores, or None (see :func:`core_split`).

    ``own`` (h, w) bool with a background frame, ``g`` (h, w) float64: the grey level above the
    threshold towards the particles (0 at the threshold); ``shape_parts`` (h, w) int: the shape
    split's parts of the component (0 outside), ``n_shape`` of them. A part that is a round disc
    stays one piece.
    """
    top = float(g[own].max())
    if not top > 0:
        return None
    discs = free = cores = None
    best, n_best = None, n_shape
    for q in _CORE_LEVELS:
        cores = None  # the last level's labels go before this level's are drawn (peak memory)
        core = own & (g >= q * top)
        n, cores, st, _ = cv2.connectedComponentsWithStats(core.view(np.uint8), connectivity=4, ltype=cv2.CV_32S)
        if n - 1 <= n_best:
            continue  # cannot make more pieces than the best so far
        area = st[:, cv2.CC_STAT_AREA].astype(np.float64)
        area[0] = 0.0
        keep = area >= max(4.0, 0.25 * float(np.median(area[1:])))  # specks of noise are no cores
        keep[0] = False
        if np.count_nonzero(keep) <= n_best:
            continue
        # a sphere's core is a disc; a texture patch or a highlight's crescent is not
        r_in = np.zeros(n)  # each core's largest distance (0 outside the cores: r_in[0] stays 0)
        np.maximum.at(r_in, cores.reshape(-1), exact_distance(core).reshape(-1))  # no index copies
        keep &= r_in >= _CORE_MIN_FILL_CORE * np.sqrt(area / np.pi)
        if np.count_nonzero(keep) <= n_best:
            continue
        if discs is None:  # only now: most components searched stop at the gates above
            shape_parts = _dense_ranks(shape_parts)  # 1..n_shape
            discs = _discs(shape_parts)
            if len(discs) == n_shape:
                return None  # every part is one round particle: nothing to cut
            free = own & ~np.isin(shape_parts, discs)  # the flood runs outside the discs; each disc is one piece
        markers = np.where(keep[cores] & free, cores, 0).astype(np.int32)
        for _ in range(3):  # a small piece that is no round particle loses its marker, and the rest flood again
            pieces = markers.copy()
            # the flood descends -g inside ``free`` (it reads no other pixel): g negated in place
            # and back, exactly (no float64 copy of the component)
            np.negative(g, out=g)
            try:
                _flood(g, pieces, free, connectivity)
            finally:
                np.negative(g, out=g)
            nxt = int(pieces.max()) + 1
            for j, v in enumerate(discs):  # a single round particle is not cut at its patches
                pieces[shape_parts == v] = nxt + j
            left = np.flatnonzero(own & (pieces == 0))  # cut off from every core by discs: to a neighbour
            if left.size:
                _take_neighbours(pieces.reshape(-1), left, pieces.shape[1])
            bad, piece_px = _piece_checks(pieces)
            n_pieces = int(np.count_nonzero(piece_px))
            bad_share = float(piece_px[bad].sum()) / float(piece_px.sum())
            small = [v for v in bad if piece_px[v] < np.median(piece_px[piece_px > 0])]  # rim specks, not merged cores
            if bad_share <= _CORE_MAX_BAD or not small or 2 * len(bad) > n_pieces:
                break  # good enough, nothing to drop, or not particles at all (texture): no second try
            markers[np.isin(markers, small)] = 0
        good = np.setdiff1d(np.flatnonzero(piece_px), bad)
        if good.size:  # round pieces far from the others' size are no sphere of the island either
            med = float(np.median(piece_px[good]))
            odd = (piece_px[good] > _CORE_SIZE_SPREAD * med) | (piece_px[good] * _CORE_SIZE_SPREAD ** 2 < med)
            bad_share += float(piece_px[good[odd]].sum()) / float(piece_px.sum())
            good = good[~odd]
        n_good = int(good.size)
        if n_good > n_best and n_good >= _CORE_MIN_PIECES and bad_share <= _CORE_MAX_BAD:  # more particles
            best, n_best = pieces, n_good
    return best


def core_split(parts: np.ndarray, comp_of: np.ndarray, comp_stats: np.ndarray, image: np.ndarray, level,
               polarity: str, connectivity: int = 2) -> int:
    """Re-cut large components at the intensity cores of their particles, in place in ``parts``.

    Parameters
    ----------
    parts : (M, N) int32 ndarray
        The partition of the shape split (changed in place).
    comp_of : (p,) int ndarray
        The connected component of the mask each part label lies in (0 for 0).
    comp_stats : (n, 5) int ndarray
        ``cv2.connectedComponentsWithStats`` statistics of the components (box, area).
    image : (M, N) ndarray
        The filtered image the threshold was applied to.
    level : float or (M, N) ndarray
        The threshold level.
    polarity : {"bright", "dark"}
    connectivity : {1, 2}

    Returns
    -------
    int
        Number of components re-cut.

    Notes
    -----
    A dense island of touching spheres (latex on a TEM grid) is one solid blob once blur and
    threshold fill the gaps between three spheres: no distance-transform maximum per sphere,
    a nearly convex outline, so the shape split leaves pieces of several spheres. The grey
    level still dips between the spheres. Each component of at least ``_CORE_MIN_AREA`` x the
    median part area is thresholded again at ``_CORE_LEVELS`` of the way from the threshold to
    its extreme grey level; the cores found (4-connected, specks below a quarter of the median
    core dropped, and cores that are not discs) seed a watershed of the grey level inside the
    component; a small piece that is not a round particle (:func:`_piece_checks`) loses its
    marker and the rest flood again (twice at most). The cut replaces the shape split's only
    when it makes more round pieces than the shape split made parts, at least
    ``_CORE_MIN_PIECES``, and the pieces that fail the tests hold at most ``_CORE_MAX_BAD`` of
    the area (they are kept as they are). A textured particle's bright patches flood into
    pieces that are not round (slices, crescents), a satellite's basin is below the 1 : 5
    rule, a pair is left to the shape split: they stay as the shape split cut them. A part of
    the shape split that is a round disc (``_CORE_DISC_FILL``, ``_CORE_DISC_SOLIDITY``) is one
    particle and stays whole; the round pieces must be of nearly equal size
    (``_CORE_SIZE_SPREAD``): without these two rules 7 textured spheres of the crowded
    benchmark field were cut into sectors.

    Measured: ``benchmarks/bench_dense_islands.py`` (20 px spheres, seeds 0 / 1) recall 0.45
    / 0.42 -> 0.999 / 0.999, precision 0.74 / 0.76 -> 0.998 / 0.999; the six AMPIS SEM images
    and ``blobs`` unchanged (also with the piece tests loosened to fill 0.75 and bad share
    0.35); the crowded 4096^2 field of the memory test (polydisperse, textured, highlighted,
    35 % touching): of 431 large components, 221 are searched (the others are made of disc-like
    parts only: ``_CORE_BOX_ASPECT``, ``_CORE_BOX_FILL``), none re-cut, the same table, about
    0.45 s per field.
    """
    if polarity not in ("bright", "dark"):
        raise ValueError(f"polarity must be 'bright' or 'dark', not {polarity!r}")
    areas = np.zeros(int(parts.max(initial=0)) + 1, np.int64)
    for r in range(0, parts.shape[0], 256):  # in strips: bincount copies its input to 8 bytes a pixel
        areas += np.bincount(parts[r:r + 256].reshape(-1), minlength=areas.size)
    areas[0] = 0
    if np.count_nonzero(areas) < 2:
        return 0
    med = float(np.median(areas[areas > 0]))
    st = comp_stats
    big = np.flatnonzero(st[1:, cv2.CC_STAT_AREA] >= max(_CORE_MIN_AREA * med, 2 * np.pi * _CORE_MIN_R_PX ** 2)) + 1
    if big.size == 0:
        return 0
    nxt = int(parts.max()) + 1
    sign = 1.0 if polarity == "bright" else -1.0
    present = np.flatnonzero(areas)
    n_parts = np.bincount(comp_of[present], minlength=st.shape[0])  # parts of each component
    # a component whose every part fills its box as a disc does is left alone (nothing to cut:
    # single round particles, pairs already cut); a piece of an island of several spheres does not
    box = np.zeros((areas.size, 2))
    for v, b in enumerate(ndimage.find_objects(parts), start=1):
        if b is not None:
            box[v] = (b[0].stop - b[0].start, b[1].stop - b[1].start)
    with np.errstate(invalid="ignore", divide="ignore"):
        disc_like = ((box.max(1) <= _CORE_BOX_ASPECT * box.min(1))
                     & (areas >= _CORE_BOX_FILL * box[:, 0] * box[:, 1]))
    not_disc = np.bincount(comp_of[present], weights=~disc_like[present], minlength=st.shape[0])
    big = big[not_disc[big] > 0]
    n_cut = 0
    for k in big.tolist():
        x, y, w, h = (int(v) for v in st[k, :4])
        sl = (slice(y, y + h), slice(x, x + w))
        win = parts[sl]
        own = np.zeros((h + 2, w + 2), bool)  # with a background frame
        inner = own[1:-1, 1:-1]
        np.equal(comp_of[win], k, out=inner)
        g = np.zeros((h + 2, w + 2))  # the frame's values are never read (outside ``own``)
        g[1:-1, 1:-1] = image[sl]
        g[1:-1, 1:-1] -= level if np.ndim(level) == 0 else np.asarray(level)[sl]
        g *= sign
        shape_parts = np.zeros((h + 2, w + 2), np.int32)
        shape_parts[1:-1, 1:-1][inner] = win[inner]
        pieces = _core_pieces(own, g, shape_parts, int(n_parts[k]), connectivity)
        if pieces is None:
            continue
        p = _dense_ranks(pieces[1:-1, 1:-1][inner])
        win[inner] = nxt + p.astype(np.int32)
        k_new = int(p.max()) + 1
        comp_of = np.concatenate([comp_of, np.full(k_new, k, comp_of.dtype)])  # other boxes overlap this one
        nxt += k_new
        n_cut += 1
    return n_cut


@register
@dataclass(frozen=True)
class Watershed(SplitStage):
    """Cut touching particles: watershed of the distance transform, kept only at real necks."""

    name = "watershed"
    h_px: float = param(
        0.4, unit="px", min=0.0, max=1000.0,
        help="minimum neck depth: the smaller distance maximum must stand h_px above the saddle",
    )
    neck_ratio: float = param(
        0.9, min=0.0, max=1.0,
        help="maximum saddle / smaller maximum of a neck (scale-aware; 1 = depth test only)",
    )
    notch: float = param(
        0.25, min=0.0, max=10.0,
        help="cut between two outline notches at least notch x the smaller piece's inscribed radius deep (0 = off)",
    )
    cores: bool = param(
        True,
        help="re-cut large components at the grey-level cores of their particles when the pieces are round "
             "(dense islands of spheres)",
    )
    hollow: bool = param(
        True,
        help="a ring around a round hole is the disc it outlines: cut and filled as one particle "
             "(hollow-looking particles, beads in bright field)",
    )
    accepts_image = True

    def apply(self, mask: np.ndarray, connectivity: int, *, image: np.ndarray | None = None, level=None,
              polarity: str | None = None) -> np.ndarray:
        """(M, N) int32 partition of ``mask``: components, with touching clusters cut.

        Parameters
        ----------
        mask : (M, N) bool ndarray
        connectivity : {1, 2}
            1 = 4-connected, 2 = 8-connected components.
        image : (M, N) ndarray, optional
            The filtered image the threshold was applied to; with ``level`` and ``polarity``
            it lets ``cores`` re-cut dense islands (:func:`core_split`). Without them the
            split is the shape split only.
        level : float or (M, N) ndarray, optional
            The threshold level.
        polarity : {"bright", "dark"}, optional

        Notes
        -----
        With ``connectivity = 1`` the candidate test runs on 8-connected components and
        the component cut is the 4-connected one at the first pixel of the outline.

        With ``hollow``, the round centres of thin rings
        (:func:`katimage.segment.geometry.hollow_holes`: holes, and the centres of rings the
        frame cuts open) are part of the mask, and of the particle, from the cut on: the
        distance transform of a ring has its ridge along the ring, whose maxima cut it into
        arcs; that of the disc it outlines has one maximum.
        Measured on bright-field bead fields (``tests/_bead_fields.py``: dark rims 0.3 of the
        radius wide, 30 % of the beads in touching pairs; interior beads): at 20 and 30 px/d
        recall 0.69 and 0.79 with 2.2 and 1.1 extra objects a bead without, 0.995 and 1.000
        with 0.00 and 0.01; at 12 px/d (the thresholded rim as wide as the hole; the centres
        pass by their light) 0.71 and 0.38 without, 0.94-0.97 and 0.03-0.06 with (ImageJ's
        Gaussian, Otsu, Fill Holes, Watershed: 0.96 and 0.10; without Fill Holes 0.59 and 0.53).
        """
        return self.apply_with_info(mask, connectivity, image=image, level=level, polarity=polarity)[0]

    def apply_with_info(self, mask: np.ndarray, connectivity: int, *, image: np.ndarray | None = None, level=None,
                        polarity: str | None = None) -> tuple[np.ndarray, dict]:
        """The partition of :meth:`apply`, and ``{"n_hollow": k}``: the background pieces taken for hollow centres."""
        n_hollow = 0
        if self.hollow:
            holes = hollow_holes(mask, image=image, polarity=polarity)
            if holes.any():
                mask = mask | holes
                n_hollow = len(cv2.findContours(holes.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)[0])
            del holes
        labels, comp_of, stats = self._shape_split(mask, connectivity)
        if self.cores and image is not None and level is not None and polarity is not None:
            core_split(labels, comp_of, stats, image, level, polarity, connectivity)
        return labels, {"n_hollow": n_hollow}

    def _shape_split(self, mask: np.ndarray, connectivity: int):
        """The partition of :meth:`apply` from the mask's shape alone (distance-transform necks, notches).

        Returns the (M, N) int32 partition, the component of each part label ((p,) int32;
        0 for 0) and the ``cv2.connectedComponentsWithStats`` statistics of the components.
        """
        mask_u8 = mask.view(np.uint8) if mask.dtype == bool else (mask > 0).astype(np.uint8)
        # the labels of cv2.connectedComponents (the same algorithm), with the boxes and areas
        n, labels, stats, _ = cv2.connectedComponentsWithStats(mask_u8, connectivity=8 if connectivity == 2 else 4,
                                                               ltype=cv2.CV_32S)
        contours, hier = cv2.findContours(mask_u8, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
        if not contours:
            return labels, np.arange(n, dtype=np.int32), stats
        outer = [c for c, h in zip(contours, hier[0]) if h[3] == -1]
        rect = np.array([cv2.boundingRect(c) for c in outer], np.int64).reshape(-1, 4)
        area = np.array([cv2.contourArea(c) for c in outer])
        # contour area is that of the pixel-centre polygon: add the half-pixel rim
        perim = np.array([cv2.arcLength(c, True) for c in outer])
        box = candidate(area + perim / 2 + 1, rect[:, 2], rect[:, 3])
        notched = np.zeros_like(box)
        if self.notch > 0:  # a small particle at the corner of a large one's box passes the box test
            rest = np.flatnonzero(~box)  # the box candidates get the notch cut of split_components
            notched[rest] = [_contour_notches(outer[j], 2)[0] is not None for j in rest.tolist()]
        # the box candidates: distance-transform necks, then notches; the others with two
        # notches: notch cuts only (a ragged outline near the noise has notches, not necks)
        picked = []
        for sel, dt in ((np.flatnonzero(box), True), (np.flatnonzero(notched), False)):
            if sel.size:
                ids = np.array([labels[outer[j][0, 0, 1], outer[j][0, 0, 0]] for j in sel.tolist()], np.int64)
                picked.append((dt, rect[sel], *_component_pixels(labels, ids, rect[sel], n)))
        if not picked:
            return labels, np.arange(n, dtype=np.int32), stats
        # the packing and the cuts run without the frame's labels (4 bytes a pixel), drawn again below
        shape = labels.shape
        del labels, contours, hier, outer
        jobs = []
        while picked:
            dt, rects, idx, j = picked.pop(0)
            jobs.append((dt, *_pack_pixels(idx, j, shape, rects, connectivity)))
            del idx, j
        cuts = []
        while jobs:
            dt, own, comp, idx, pidx = jobs.pop(0)
            if dt:
                parts = split_components(own, self.h_px, self.neck_ratio, connectivity, self.notch, comp=comp)
            else:
                parts = comp
                notch_cuts(parts, self.notch)
            del own, comp
            got = parts.reshape(-1)[pidx]
            new = got > 0
            cuts.append((idx[new], got[new], int(parts.max(initial=0))))
            del parts, got, new, idx, pidx
        _, labels = cv2.connectedComponents(mask_u8, connectivity=8 if connectivity == 2 else 4, ltype=cv2.CV_32S)
        nxt = n - 1
        comp_of = [np.arange(n, dtype=np.int32)]
        flat = labels.reshape(-1)
        while cuts:
            idx, got, k = cuts.pop(0)
            of = np.zeros(k, np.int32)
            for i in range(0, idx.size, 1 << 20):  # in chunks: no temporaries of all the cut pixels
                part, at = got[i:i + (1 << 20)], idx[i:i + (1 << 20)]
                of[part - 1] = flat[at]  # every pixel of a part lies in one component
                part += nxt  # unique ids above the component labels
                flat[at] = part
            comp_of.append(of)
            del idx, got
            nxt += k
        return labels, np.concatenate(comp_of), stats


@register
@dataclass(frozen=True)
class NoSplit(SplitStage):
    """Do not split touching particles (the label stage labels the mask as it is)."""

    name = "none"

    def apply(self, mask: np.ndarray, connectivity: int) -> None:
        return None
