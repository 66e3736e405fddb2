"""Scene files naming a Wavefront OBJ mesh (``framework.core.mesh``): good files, and one-line
errors naming the file, the face (index and line) and what was wrong for bad ones."""

from __future__ import annotations

import os
import textwrap

import pytest

from framework.core.errors import ConfigError
from framework.core.scene import load_scene
from framework.harness.sweep.scenario import load_scene_or_scenario, shipped_scenes

pytest.importorskip("tinyobjloader", reason="tinyobjloader (a core dependency) is not installed")

MTL = "newmtl white\nKd 0.8 0.7 0.6\nnewmtl lamp\nKd 0 0 0\nKe 5 4 3\n"
# a unit square floor facing +y, a wall facing +z and a lamp facing -y
OBJ = """\
mtllib box.mtl
v 0 0 0
v 0 0 1
v 1 0 1
v 1 0 0
v 0 1 0
v 1 1 0
o floor
usemtl white
f 1 2 3 4
o wall
f 1 4 6 5
o lamp
usemtl lamp
f 5 6 3 2
"""
SCENE = "mesh: box.obj\ncamera: {position: [0.5, 0.5, 3], look_at: [0.5, 0.5, 0]}\n"


def _files(tmp_path, obj=OBJ, mtl=MTL, scene=SCENE):
    (tmp_path / "box.obj").write_text(textwrap.dedent(obj))
    if mtl is not None:
        (tmp_path / "box.mtl").write_text(mtl)
    path = tmp_path / "scene.yaml"
    path.write_text(scene)
    return path


def test_quads_become_faces_and_emissive_quads_lights(tmp_path):
    scene = load_scene(_files(tmp_path))
    assert [f.name for f in scene.faces] == ["floor#0", "wall#1"]
    floor, wall = scene.faces
    assert floor.origin == (0.0, 0.0, 0.0) and floor.u == (0.0, 0.0, 1.0) and floor.v == (1.0, 0.0, 0.0)
    assert floor.albedo == pytest.approx((0.8, 0.7, 0.6))
    cross = lambda a, b: (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    assert cross(floor.u, floor.v) == (0.0, 1.0, 0.0)  # the OBJ's counter-clockwise front
    assert cross(wall.u, wall.v) == (0.0, 0.0, 1.0)
    (lamp,) = scene.lights
    assert lamp.radiance == (5.0, 4.0, 3.0) and cross(lamp.u, lamp.v)[1] < 0
    assert scene.camera is not None and scene.camera.position == (0.5, 0.5, 3.0)


def test_yaml_faces_and_lights_are_kept_beside_the_mesh(tmp_path):
    extra = ("faces:\n- {name: extra, origin: [0, 0, 2], u: [1, 0, 0], v: [0, 1, 0], "
             "albedo: [0.5, 0.5, 0.5]}\n")
    scene = load_scene(_files(tmp_path, scene=SCENE + extra))
    assert [f.name for f in scene.faces] == ["extra", "floor#0", "wall#1"]


def _error(tmp_path, **files) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_scene(_files(tmp_path, **files))
    assert "\n" not in str(info.value)
    return info.value


def test_a_quad_off_its_parallelogram_names_face_line_and_deviation(tmp_path):
    error = _error(tmp_path, obj=OBJ.replace("v 1 0 1", "v 1.01 0 1"))
    assert str(tmp_path / "box.obj") in str(error)
    assert error.key == "face 0 (line 10)"
    assert "0.01 m off" in str(error) and "parallelogram within 0.0001" in str(error)


def test_the_tolerance_is_a_scene_key(tmp_path):
    scene = load_scene(_files(tmp_path, obj=OBJ.replace("v 1 0 1", "v 1.01 0 1"),
                              scene=SCENE + "parallelogram_tolerance: 0.02\n"))
    assert len(scene.faces) == 2
    error = _error(tmp_path, scene=SCENE + "parallelogram_tolerance: 2\n")
    assert error.key == "parallelogram_tolerance"


def test_triangles_and_polygons_are_refused(tmp_path):
    error = _error(tmp_path, obj=OBJ.replace("f 1 4 6 5", "f 1 4 6"))
    assert error.key == "face 1 (line 12)" and "triangle" in str(error)
    assert "no triangles" in str(error)
    error = _error(tmp_path, obj=OBJ.replace("f 1 4 6 5", "f 1 4 6 5 2"))
    assert "polygon of 5 corners" in str(error)


def test_missing_material_file_and_material(tmp_path):
    error = _error(tmp_path, mtl=None)
    assert error.key == "line 1: mtllib" and "box.mtl" in str(error)
    error = _error(tmp_path, obj=OBJ.replace("usemtl lamp", "usemtl glass"))
    assert "glass" in str(error) and "without warnings" in str(error)
    error = _error(tmp_path, obj=OBJ.replace("usemtl white\n", ""))
    assert error.key == "face 0 (line 9)" and "no material" in str(error)


@pytest.mark.parametrize("vertex, fragment", [
    ("v nan 0 0", "finite decimal numbers"), ("v inf 0 0", "finite decimal numbers"),
    ("v 1e999 0 0", "vertex 0 (line 2)"), ("v 1e12 0 0", "within +-1e+09"),
    ("v 0 0", "finite decimal numbers"),
])
def test_hostile_coordinates_are_refused(tmp_path, vertex, fragment):
    error = _error(tmp_path, obj=OBJ.replace("v 0 0 0", vertex, 1))
    assert fragment in str(error)


@pytest.mark.parametrize("mtl, key", [
    ("newmtl white\nKd 1.5 0 0\nnewmtl lamp\nKe 1 1 1\n", "material 'white': Kd"),
    ("newmtl white\nKd 0.5 0.5 0.5\nnewmtl lamp\nKe nan 1 1\n", "material 'lamp': Ke"),
    ("newmtl white\nKd 0.5 0.5 0.5\nnewmtl lamp\nKe -1 1 1\n", "material 'lamp': Ke"),
])
def test_hostile_materials_are_refused(tmp_path, mtl, key):
    assert _error(tmp_path, mtl=mtl).key == key


def test_out_of_range_indices_and_huge_counts(tmp_path):
    error = _error(tmp_path, obj=OBJ.replace("f 1 2 3 4", "f 1 2 3 99"))
    assert error.key == "face 0 (line 10)" and "vertex indices of the 6 vertices" in str(error)
    error = _error(tmp_path, obj=OBJ.replace("f 1 2 3 4", "f 1 2 3 -99"))
    assert "invalid relative vertex index). Line 10" in str(error)  # tinyobjloader's words
    huge = OBJ + "f " + " ".join(["1"] * 5000) + "\n"
    assert "polygon of 5000 corners" in str(_error(tmp_path, obj=huge))


def test_a_mesh_outside_the_scene_folder_is_refused(tmp_path):
    inner = tmp_path / "scenes"
    inner.mkdir()
    _files(tmp_path)
    (inner / "scene.yaml").write_text("mesh: ../box.obj\n")
    with pytest.raises(ConfigError, match="inside the scene's folder"):
        load_scene(inner / "scene.yaml")
    os.symlink(tmp_path / "box.obj", inner / "link.obj")
    (inner / "scene.yaml").write_text("mesh: link.obj\n")
    with pytest.raises(ConfigError, match="inside the scene's folder"):
        load_scene(inner / "scene.yaml")
    (inner / "scene.yaml").write_text(f"mesh: {tmp_path / 'box.obj'}\n")
    with pytest.raises(ConfigError, match="relative path"):
        load_scene(inner / "scene.yaml")


def test_a_material_file_outside_the_scene_folder_is_refused(tmp_path):
    error = _error(tmp_path, obj=OBJ.replace("mtllib box.mtl", "mtllib ../box.mtl"))
    assert error.key == "line 1: mtllib" and "inside the scene's folder" in str(error)


def test_an_inline_scene_cannot_name_a_mesh(tmp_path):
    _files(tmp_path)
    scenario = tmp_path / "s.yaml"
    scenario.write_text("scene: {mesh: box.obj}\naxes: {bins: [16], a_min: [1/4], method: [ar]}\n")
    assert len(load_scene_or_scenario(scenario).faces) == 2  # found beside the scenario


@pytest.mark.parametrize("name, faces, lights", [("furnished_room", 975, 6),
                                                 ("building_floor", 4686, 38)])
def test_shipped_mesh_scenes_load(name, faces, lights):
    scene = load_scene_or_scenario(name)
    assert (len(scene.faces), len(scene.lights)) == (faces, lights)
    assert scene.camera is not None
    assert shipped_scenes()[name].with_suffix(".obj").stat().st_size < 400 * 1024


def test_the_generator_writes_the_shipped_meshes(tmp_path):
    import importlib.util

    from tests.conftest import ROOT

    spec = importlib.util.spec_from_file_location("make_meshes", ROOT / "tools" / "make_meshes.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    for stem, make in module.SCENES.items():
        make().write(stem, tmp_path)
        for suffix in (".obj", ".mtl"):
            shipped = shipped_scenes()[stem].with_suffix(suffix)
            assert (tmp_path / f"{stem}{suffix}").read_text() == shipped.read_text()


def test_more_faces_than_the_bound_are_refused(tmp_path):
    from framework.core.mesh import MAX_MESH_FACES

    many = OBJ + "usemtl white\n" + "f 1 2 3 4\n" * (MAX_MESH_FACES + 1)
    error = _error(tmp_path, obj=many)
    assert error.key == "faces" and f"at most {MAX_MESH_FACES} faces" in str(error)


def test_the_shipped_room_faces_into_itself():
    """The shell's walls, floor and ceiling face the room's inside; every lamp faces down."""
    import numpy as np

    scene = load_scene_or_scenario("furnished_room")
    centre = np.array([4.0, 1.5, 3.2])
    shell = [f for f in scene.faces if f.name.startswith("room")]
    assert len(shell) == 6
    for face in shell:
        o, u, v = (np.array(x) for x in (face.origin, face.u, face.v))
        assert np.cross(u, v) @ (centre - (o + (u + v) / 2)) > 0, face.name
    assert all(np.cross(light.u, light.v)[1] < 0 for light in scene.lights)


def test_a_mesh_scene_works_where_scene_files_do(tmp_path):
    from typer.testing import CliRunner

    from framework.cli.app import app
    from framework.harness.sweep.scenario import load_scenario

    path = _files(tmp_path)
    out = tmp_path / "box.png"
    result = CliRunner().invoke(app, ["render", str(path), "--out", str(out), "--bins", "16",
                                      "--amin", "1/4", "--bounces", "1", "--size", "24x16"])
    assert result.exit_code == 0, result.output
    assert out.stat().st_size > 0
    scenario = tmp_path / "s.yaml"
    scenario.write_text("scene: scene.yaml\naxes: {bins: [16], a_min: [1/4], method: [ar]}\n")
    assert [f.name for f in load_scenario(scenario).scene.faces] == ["floor#0", "wall#1"]


def test_a_fifo_or_an_oversized_mesh_is_refused_without_reading(tmp_path):
    from framework.core.yamlfile import MAX_FILE_BYTES

    path = _files(tmp_path)
    (tmp_path / "box.obj").unlink()
    os.mkfifo(tmp_path / "box.obj")  # reading it would block
    with pytest.raises(ConfigError, match="not a file"):
        load_scene(path)
    (tmp_path / "box.obj").unlink()
    (tmp_path / "box.obj").write_text(OBJ + "# " + "x" * MAX_FILE_BYTES + "\n")
    with pytest.raises(ConfigError, match="at most 8 MiB"):
        load_scene(path)
