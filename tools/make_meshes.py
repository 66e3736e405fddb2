"""Writes the shipped mesh scenes (deterministic): ``furnished_room.obj`` (about 1,000 quads)
and ``building_floor.obj`` (about 5,000), each with its ``.mtl``, into
``framework/scenarios/scenes/``.

    python tools/make_meshes.py

Every face is an axis-aligned rectangle (exact parallelograms in 4-decimal coordinates): boxes
face outwards, room shells inwards, ceiling lamps are emissive quads facing down. Units are
metres, y up. The scene YAMLs that name the meshes (camera, description) are written by hand.
"""

from __future__ import annotations

from pathlib import Path

HERE = Path(__file__).resolve().parents[1] / "framework" / "scenarios" / "scenes"
HEIGHT = 3.0
MATERIALS = {
    "wall": ("0.78 0.76 0.72", None), "floor": ("0.45 0.38 0.30", None),
    "ceiling": ("0.85 0.85 0.85", None), "desk": ("0.62 0.45 0.28", None),
    "metal": ("0.35 0.36 0.38", None), "chair": ("0.18 0.30 0.60", None),
    "shelf": ("0.70 0.62 0.48", None), "book": ("0.60 0.15 0.12", None),
    "screen": ("0.05 0.05 0.06", None),
    "lamp": ("0 0 0", "20 18 15"),
}
# the six sides of a box: (axis, which end, the two other axes in the order giving u x v outwards)
_SIDES = ((0, 0, (2, 1)), (0, 1, (1, 2)), (1, 0, (0, 2)), (1, 1, (2, 0)),
          (2, 0, (1, 0)), (2, 1, (0, 1)))


class Obj:
    """An OBJ under construction: vertices, and faces grouped by object and material."""

    def __init__(self) -> None:
        self.vertices: list[tuple[float, float, float]] = []
        self._index: dict[tuple[float, float, float], int] = {}
        self.lines: list[str] = []
        self.faces = 0
        self._state = (None, None)

    def quad(self, obj: str, material: str, corners) -> None:
        """One quad of 4 corners, counter-clockwise seen from its front."""
        if self._state[0] != obj:
            self.lines.append(f"o {obj}")
        if self._state[1] != material or self._state[0] != obj:
            self.lines.append(f"usemtl {material}")
        self._state = (obj, material)
        indices = []
        for corner in corners:
            key = tuple(round(x, 4) + 0.0 for x in corner)  # + 0.0: no -0
            if key not in self._index:
                self.vertices.append(key)
                self._index[key] = len(self.vertices)
            indices.append(str(self._index[key]))
        self.lines.append("f " + " ".join(indices))
        self.faces += 1

    def rect(self, obj: str, material: str, origin, u, v) -> None:
        """The rectangle ``origin + a u + b v`` (front side u x v)."""
        o = origin
        p1 = tuple(a + b for a, b in zip(o, u))
        p3 = tuple(a + b for a, b in zip(o, v))
        p2 = tuple(a + b + c for a, b, c in zip(o, u, v))
        self.quad(obj, material, (o, p1, p2, p3))

    def box(self, obj: str, material: str, lo, hi, skip=(), inward: bool = False) -> None:
        """An axis-aligned box's sides facing out (or in); ``skip``: (axis, end) pairs left out
        (a side on the floor, or against a wall)."""
        for axis, end, (a, b) in _SIDES:
            if (axis, end) in skip:
                continue
            if inward:
                a, b = b, a
            origin = [lo[0], lo[1], lo[2]]
            origin[axis] = hi[axis] if end else lo[axis]
            u, v = [0.0] * 3, [0.0] * 3
            u[a], v[b] = hi[a] - lo[a], hi[b] - lo[b]
            self.rect(obj, material, tuple(origin), tuple(u), tuple(v))

    def lamp(self, obj: str, x: float, z: float, size: float, y: float = HEIGHT - 0.01) -> None:
        """A square ceiling lamp centred at (x, z), emitting downwards."""
        h = size / 2
        self.rect(obj, "lamp", (x - h, y, z - h), (size, 0.0, 0.0), (0.0, 0.0, size))

    def write(self, stem: str, folder: Path = HERE) -> Path:
        """Writes ``<stem>.obj`` and ``<stem>.mtl`` into ``folder``; returns the OBJ's path."""
        number = lambda x: f"{x:.4f}".rstrip("0").rstrip(".")
        text = [f"# {stem}: written by make_meshes.py; {self.faces} quads", f"mtllib {stem}.mtl"]
        text += [f"v {number(x)} {number(y)} {number(z)}" for x, y, z in self.vertices]
        path = folder / f"{stem}.obj"
        path.write_text("\n".join(text + self.lines) + "\n")
        mtl = []
        for name, (kd, ke) in MATERIALS.items():
            mtl += [f"newmtl {name}", f"Kd {kd}"] + ([f"Ke {ke}"] if ke else [])
        (folder / f"{stem}.mtl").write_text("\n".join(mtl) + "\n")
        return path


FLOOR, TOP = ((1, 0),), ((1, 1),)


def shell(obj: Obj, name: str, size: tuple[float, float], rooms) -> None:
    """The walls of a storey of ``size`` (x, z) facing inwards, and a floor and a ceiling for
    each room ``(x0, z0, x1, z1)`` (one face per room, not one for the storey: direct light
    is taken at the centres of the compact tree's leaves, and a leaf of a storey-wide floor may
    have its centre under a wall)."""
    obj.box(name, "wall", (0.0, 0.0, 0.0), (size[0], HEIGHT, size[1]), FLOOR + TOP, inward=True)
    for x0, z0, x1, z1 in rooms:
        obj.rect(f"{name}_floor", "floor", (x0, 0.0, z0), (0.0, 0.0, z1 - z0), (x1 - x0, 0.0, 0.0))
        obj.rect(f"{name}_ceiling", "ceiling", (x0, HEIGHT, z0), (x1 - x0, 0.0, 0.0),
                 (0.0, 0.0, z1 - z0))


def desk(obj: Obj, name: str, x: float, z: float, w: float = 1.4, d: float = 0.7) -> None:
    """A desk with a 4 cm top at 0.75 m, four legs, a monitor on a stand."""
    obj.box(name, "desk", (x, 0.71, z), (x + w, 0.75, z + d))
    for lx, lz in ((x + 0.03, z + 0.03), (x + w - 0.08, z + 0.03), (x + 0.03, z + d - 0.08),
                   (x + w - 0.08, z + d - 0.08)):
        obj.box(name, "metal", (lx, 0.0, lz), (lx + 0.05, 0.71, lz + 0.05), FLOOR + TOP)
    mx = x + w / 2
    obj.box(name, "metal", (mx - 0.04, 0.75, z + 0.12), (mx + 0.04, 0.95, z + 0.18), FLOOR)
    obj.box(name, "screen", (mx - 0.3, 0.95, z + 0.1), (mx + 0.3, 1.3, z + 0.14))


def chair(obj: Obj, name: str, x: float, z: float, back_at_high_z: bool = True) -> None:
    """A chair: seat at 0.45 m, a back, four legs (axis-aligned, back towards +z or -z)."""
    s = 0.45
    obj.box(name, "chair", (x, 0.42, z), (x + s, 0.47, z + s))
    bz = z + s - 0.05 if back_at_high_z else z
    obj.box(name, "chair", (x, 0.47, bz), (x + s, 0.95, bz + 0.05), FLOOR)
    for lx, lz in ((x, z), (x + s - 0.04, z), (x, z + s - 0.04), (x + s - 0.04, z + s - 0.04)):
        obj.box(name, "metal", (lx, 0.0, lz), (lx + 0.04, 0.42, lz + 0.04), FLOOR + TOP)


def shelf(obj: Obj, name: str, x: float, z: float, w: float = 1.0, boards: int = 4,
          books: int = 3) -> None:
    """A shelf against a wall at low z: two sides, a back, boards, a few books per board."""
    d, h = 0.35, 2.0
    obj.box(name, "shelf", (x, 0.0, z), (x + 0.02, h, z + d), FLOOR)
    obj.box(name, "shelf", (x + w - 0.02, 0.0, z), (x + w, h, z + d), FLOOR)
    obj.box(name, "shelf", (x + 0.02, 0.0, z), (x + w - 0.02, h, z + 0.01), FLOOR + ((2, 0),))
    for k in range(boards):
        y = 0.05 + k * (h - 0.1) / (boards - 1)
        obj.box(name, "shelf", (x + 0.02, y, z + 0.01), (x + w - 0.02, y + 0.025, z + d))
        if k == boards - 1:
            continue
        for b in range(books):
            bx = x + 0.06 + b * (w - 0.1) / books
            obj.box(name, "book", (bx, y + 0.025, z + 0.04),
                    (bx + 0.08 + 0.02 * (b % 3), y + 0.3 - 0.03 * (b % 2), z + 0.26), ((1, 0),))


def furnish_office(obj: Obj, prefix: str, x0: float, z0: float, cols: int, rows: int,
                   shelves: int) -> None:
    """Rows of desks with chairs, and shelves along the wall at z0."""
    for r in range(rows):
        for c in range(cols):
            x, z = x0 + 0.6 + 1.8 * c, z0 + 1.4 + 1.6 * r
            desk(obj, f"{prefix}desk{r}_{c}", x, z)
            chair(obj, f"{prefix}chair{r}_{c}", x + 0.48, z + 0.8)
    for s in range(shelves):
        shelf(obj, f"{prefix}shelf{s}", x0 + 0.3 + 1.2 * s, z0 + 0.02)


def furnished_room() -> Obj:
    """An office of 8 m x 6.4 m x 3 m: 3 rows of 4 desks with chairs and monitors, 3 shelves
    of books, 6 ceiling lamps."""
    obj = Obj()
    shell(obj, "room", (8.0, 6.4), [(0.0, 0.0, 8.0, 6.4)])
    furnish_office(obj, "", 0.5, 0.0, cols=4, rows=3, shelves=3)
    for k in range(6):
        obj.lamp(f"lamp{k}", 1.6 + 2.4 * (k % 3), 1.8 + 2.8 * (k // 3), 0.6)
    return obj


def wall_with_doors(obj: Obj, name: str, along: int, at: float, start: float, end: float,
                    doors: tuple[float, ...], width: float = 1.0, t: float = 0.1) -> None:
    """A wall slab of thickness ``t`` along x (``along`` 0) or z (2), centred on ``at``, from
    ``start`` to ``end``, with door openings of ``width`` x 2.1 m starting at ``doors``."""
    def slab(a: float, b: float, y0: float, y1: float) -> None:
        lo, hi = [0.0, y0, 0.0], [0.0, y1, 0.0]
        lo[along], hi[along] = a, b
        lo[2 - along], hi[2 - along] = at - t / 2, at + t / 2
        obj.box(name, "wall", tuple(lo), tuple(hi), ((1, 0),) if y0 == 0 else TOP)
    edge = start
    for door in doors:
        slab(edge, door, 0.0, HEIGHT)
        slab(door, door + width, 2.1, HEIGHT)
        edge = door + width
    slab(edge, end, 0.0, HEIGHT)


def building_floor() -> Obj:
    """A floor of 40 m x 15 m: a corridor along x between two rows of 5 offices (8 m x 6 m)
    with door openings to the corridor and to the next office, 6 desks and a shelf in each,
    three lamps in every office and 8 in the corridor."""
    obj = Obj()
    length, depth = 40.0, 15.0
    offices = [(8.0 * k, z0, 8.0 * k + 8.0, z0 + 6.0) for k in range(5) for z0 in (0.0, 9.0)]
    shell(obj, "shell", (length, depth), [*offices, (0.0, 6.0, length, 9.0)])
    for side, (z0, wall_z) in enumerate(((0.0, 6.0), (9.0, 9.0))):
        wall_with_doors(obj, f"corridor_wall{side}", 0, wall_z, 0.0, length,
                        tuple(8.0 * k + 3.5 for k in range(5)))
        for k in range(5):
            x0 = 8.0 * k
            if k:
                wall_with_doors(obj, f"wall{side}_{k}", 2, x0, z0, z0 + 6.0, (z0 + 2.5,))
            furnish_office(obj, f"o{side}_{k}_", x0 + 0.3, z0 + (0.2 if side else 0.0),
                           cols=3, rows=2, shelves=1)
            for m in range(3):
                obj.lamp(f"lamp{side}_{k}_{m}", x0 + 1.5 + 2.5 * m, z0 + 3.0, 0.6)
    for k in range(8):
        obj.lamp(f"corridor_lamp{k}", 2.5 + 5.0 * k, 7.5, 0.5)
    return obj


SCENES = {"furnished_room": furnished_room, "building_floor": building_floor}

if __name__ == "__main__":
    for stem, make in SCENES.items():
        mesh = make()
        path = mesh.write(stem)
        print(f"{path.name}: {mesh.faces} quads, {len(mesh.vertices)} vertices, "
              f"{path.stat().st_size // 1024} KiB")
