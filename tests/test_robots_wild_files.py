"""Robot files as third parties write them: valid forms the loader used to refuse or break on, files that used to
load into silently wrong models, a world whose up axis is not z, and the identification flags of every command
that identifies. Every robot is built here (synthetic URDF/MJCF strings in tmp_path, or a modified copy of
example-robot-data's Solo12).

* a ``world`` link joined to the base by a ``floating`` joint is a floating base rooted at the base link;
* a link and a joint with the same name (frames are looked up by type);
* an MJCF free joint inheriting ``armature`` / ``damping`` from a default class; a conversion mismatch names the
  MJCF feature and the body; missing mesh files with explicit ``<inertial>`` load without the meshes;
* a number urdfdom cannot read (``ixz="0.01\\n"``) is refused naming link and attribute, not built as zero;
* ``<mimic>`` joints restrict the group to the elements that map mimic pairs onto mimic pairs;
* masses beyond float64's squared range are refused with the figure; the MJCF model name is the parsed one;
* ``up_axis`` / ``--up-axis`` rotates a y-up file's world so that its up axis is z;
* identify, show and view take the same identification flags and find the same group.
"""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

from morphsym.cli.main import build_parser, main
from morphsym.robots import identify, load_robot, synthetic
from morphsym.robots.mjcf import MJCFError
from morphsym.robots.robot import URDFError

QUAD = synthetic.quadruped()


def _write(tmp_path, name: str, text: str):
    p = tmp_path / name
    p.write_text(text)
    return p


def _group(robot, **kw) -> str:
    return identify(robot, allow_trivial=True, **kw).group.name


# ------------------------------------------------------------------ 4. valid files refused or broken
def _world_floating(extra: str = "") -> str:
    return QUAD.replace('<robot name="synthetic_quadruped">',
                        '<robot name="wq">\n  <link name="world"/>\n  <joint name="floating_base_joint" '
                        'type="floating">\n    <parent link="world"/>\n    <child link="trunk"/>\n'
                        '    <origin xyz="0 0 0.4" rpy="0 0 0"/>\n  </joint>\n' + extra)


def test_world_link_with_a_floating_joint_is_a_floating_base(tmp_path):
    with pytest.warns(UserWarning, match="floating_base_joint"):
        robot = load_robot(_write(tmp_path, "wq.urdf", _world_floating()))
    reference = load_robot(_write(tmp_path, "q.urdf", QUAD))
    assert robot.floating_base and robot.joint_names == reference.joint_names
    assert "floating_base_joint" not in robot.joint_names and "world" not in [f.name for f in robot.model.frames]
    assert any("'trunk'" in n and "floating" in n for n in robot.load_notes)
    assert _group(robot) == _group(reference) == "K4"


def test_world_floating_joint_note_is_printed(tmp_path, capsys):
    path = _write(tmp_path, "wq.urdf", _world_floating())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["identify", str(path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"note: .*floating_base_joint", out) and "group K4" in out


def test_world_with_a_floating_joint_and_other_children_is_refused(tmp_path):
    extra = ('  <link name="camera"><inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" '
             'iyz="0" izz="1e-4"/></inertial></link>\n  <joint name="cam_mount" type="fixed"><parent link="world"/>'
             '<child link="camera"/></joint>\n')
    with pytest.raises(URDFError, match="floating joint 'floating_base_joint' and 1 other"):
        load_robot(_write(tmp_path, "wq2.urdf", _world_floating(extra)))


def test_a_link_and_a_joint_with_the_same_name(tmp_path):
    # each knee joint takes the name of its child link (the leg's end effector): URDF allows it
    text = QUAD
    for leg in ("lf", "rf", "lh", "rh"):
        text = text.replace(f'name="{leg}_kfe"', f'name="{leg}_shank"')
    robot = load_robot(_write(tmp_path, "same.urdf", text))
    sym = identify(robot)
    assert sym.group.name == "K4" and sorted(sym.limb_names) == ["lf_shank", "lh_shank", "rf_shank", "rh_shank"]
    assert [robot.model.names[j] for j in robot.limb_joint_ids] == sym.limb_names
    from morphsym.robots.verification import symmetrize

    exact = symmetrize(robot, sym)  # orbit-averages the limb frames: a lookup by name and frame type
    assert len(exact.symmetry.group) == 4


_LEG = ('<body name="{n}" pos="{x} {y} 0"><joint name="{n}_j" type="hinge" axis="0 1 0"/>'
        '<geom type="capsule" fromto="0 0 0 0 0 -0.2" size="0.02" mass="0.5"/></body>')


def _mjcf(default: str = "", root: str = '<freejoint name="root"/>',
          geom: str = '<geom type="box" size="0.2 0.1 0.05" mass="5"/>', name: str = "quad", assets: str = "",
          tail: str = "", head: str = "") -> str:
    legs = "".join(_LEG.format(n=n, x=x, y=y) for n, x, y in
                   (("lf", .2, .1), ("rf", .2, -.1), ("lh", -.2, .1), ("rh", -.2, -.1)))
    return (f'{head}<mujoco model="{name}"><default>{default}</default>{assets}<worldbody><body name="torso" '
            f'pos="0 0 0.3">{root}{geom}{legs}</body></worldbody>{tail}</mujoco>')


@pytest.mark.parametrize("default", ['<joint armature="0.01"/>', '<joint damping="0.3" armature="0.02"/>',
                                     '<default class="legs"><joint armature="0.05"/></default>'])
def test_mjcf_free_joint_inheriting_armature_from_a_default_class(tmp_path, default):
    text = _mjcf(default, root='<joint name="root" type="free"/>')
    if 'class="legs"' in default:
        text = text.replace('<body name="torso"', '<body name="torso" childclass="legs"')
    robot = load_robot(_write(tmp_path, "armature.xml", text))
    assert robot.floating_base and robot.mjcf_residual <= 1e-8
    assert np.all(robot.model.armature[:6] > 0)
    assert _group(robot) == "K4"


@pytest.mark.filterwarnings("ignore:MuJoCo, compiling tendon.xml")  # MuJoCo's note on the tendon's armature
def test_mjcf_conversion_mismatch_names_the_feature_and_the_body(tmp_path):
    tendon = ('<tendon><fixed name="t" armature="0.1"><joint joint="lf_j" coef="1"/><joint joint="rf_j" coef="1"/>'
              '</fixed></tendon>')
    with pytest.raises(MJCFError) as err:
        load_robot(_write(tmp_path, "tendon.xml", _mjcf(tail=tendon)))
    msg = str(err.value)
    assert "tendon armature" in msg and re.search(r"body '(lf|rf)'", msg), msg


def test_mjcf_ball_joint_refusal_names_the_feature_and_the_body(tmp_path):
    text = _mjcf().replace('<joint name="lf_j" type="hinge" axis="0 1 0"/>', '<joint name="lf_j" type="ball"/>')
    with pytest.raises(MJCFError, match="<joint type=\"ball\"> 'lf_j' of body 'lf'"):
        load_robot(_write(tmp_path, "ball.xml", text))


_MESH_ASSET = '<asset><mesh name="shell" file="meshes/shell.stl"/></asset>'


def test_mjcf_with_missing_meshes_and_explicit_inertials_loads_without_them(tmp_path):
    geom = ('<inertial pos="0 0 0" mass="5" diaginertia="0.02 0.07 0.08"/><geom name="shell_geom" type="mesh" '
            'mesh="shell"/>')
    with pytest.warns(UserWarning, match="missing"):
        robot = load_robot(_write(tmp_path, "meshes.xml", _mjcf(geom=geom, assets=_MESH_ASSET)))
    assert any("shell" in n for n in robot.load_notes)
    assert abs(robot.mjmodel.body_mass[1] - 5.0) < 1e-12 and _group(robot) == "K4"


def test_mjcf_missing_mesh_that_gives_a_body_its_inertia_is_refused(tmp_path):
    geom = '<geom type="mesh" mesh="shell" mass="5"/>'
    with pytest.raises(MJCFError, match="body 'torso' takes its inertia from a geom whose mesh file is missing"):
        load_robot(_write(tmp_path, "meshes2.xml", _mjcf(geom=geom, assets=_MESH_ASSET)))


# ------------------------------------------------------------------ 5. silently wrong models
@pytest.mark.parametrize("key,value", [("ixz", "0.0002\n"), ("ixx", "0.03 "), ("ixz", "0.0002\n   ")])
def test_a_number_urdfdom_cannot_read_is_refused_naming_link_and_attribute(tmp_path, key, value):
    i = QUAD.index('<link name="trunk">')
    j = QUAD.index("</link>", i)
    trunk = re.sub(rf'{key}="[^"]*"', f'{key}="{value}"', QUAD[i:j])
    with pytest.raises(URDFError) as err:
        load_robot(_write(tmp_path, "lb.urdf", QUAD[:i] + trunk + QUAD[j:]))
    msg = str(err.value)
    assert "link 'trunk'" in msg and f"{key}=" in msg and "urdfdom" in msg, msg


def _solo_with(tmp_path, mimic: str):
    from morphsym.robots.library import resolve

    src = resolve("solo")[1].read_text()
    head = '<joint name="FR_KFE" type="revolute">'
    assert head in src
    return _write(tmp_path, "solo_mimic.urdf", src.replace(head, head + "\n    " + mimic))


def test_mimic_joint_keeps_only_elements_that_preserve_the_mimic_relation(tmp_path):
    robot = load_robot(_solo_with(tmp_path, '<mimic joint="FL_KFE" multiplier="1" offset="0"/>'))
    assert robot.mimics == [("FR_KFE", "FL_KFE", 1.0, 0.0)]
    sym = identify(robot, allow_trivial=True)
    assert sym.group.name == "C2" and sym.group.names == ["e", "g_s"]
    from morphsym.robots.spec import rejected_candidates

    reasons = {c["name"]: c["reason"] for c in rejected_candidates(sym)}
    assert "mimic relation FR_KFE = 1 FL_KFE" in reasons["g_t"]


def test_mimic_with_a_multiplier_breaks_the_mirror(tmp_path):
    robot = load_robot(_solo_with(tmp_path, '<mimic joint="FL_KFE" multiplier="2" offset="0"/>'))
    assert _group(robot) == "C1"  # q_FR = 2 q_FL maps to q_FL = 2 q_FR under g_s: not the same relation


def test_masses_beyond_float64_squares_are_refused_with_the_figure(tmp_path):
    big = re.sub(r'(mass value|ixx|ixy|ixz|iyy|iyz|izz)="([^"]*)"',
                 lambda m: f'{m.group(1)}="{float(m.group(2)) * 1e200:.15g}"', QUAD)
    total = sum(float(x) for x in re.findall(r'mass value="([^"]*)"', big))
    with pytest.raises(URDFError) as err:
        load_robot(_write(tmp_path, "big.urdf", big))
    assert f"{total:.3g}" in str(err.value) and "overflow" in str(err.value)


@pytest.mark.parametrize("text,name", [(_mjcf(name="A&amp;B"), "A&B"),
                                       (_mjcf(name="new", head='<!-- <mujoco model="old"> -->\n'), "new")])
def test_mjcf_model_name_is_read_from_the_parsed_model(tmp_path, text, name):
    assert load_robot(_write(tmp_path, "named.xml", text)).name == name


# ------------------------------------------------------------------ 6. the up axis
def _y_up(tmp_path):
    """The synthetic quadruped in a y-up world (its lateral axis along z): a massless root link rotated by -90
    degrees about x above the trunk."""
    text = QUAD.replace('<link name="trunk">', '<link name="base_y"/>\n  <joint name="to_trunk" type="fixed">'
                        '<parent link="base_y"/><child link="trunk"/><origin xyz="0 0 0" '
                        'rpy="-1.5707963267948966 0 0"/></joint>\n  <link name="trunk">')
    return _write(tmp_path, "yup.urdf", text)


def test_y_up_file_needs_its_up_axis(tmp_path):
    path = _y_up(tmp_path)
    sym_z = identify(load_robot(path), allow_trivial=True)
    assert sym_z.group.name != "K4" and sym_z.kinetic_only  # a mirror read as flipping gravity
    robot = load_robot(path, up_axis="y")
    assert np.allclose(robot.world_rotation @ [0, 1, 0], [0, 0, 1])
    assert _group(robot) == "K4"


def test_up_axis_auto_detects_y_and_says_so(tmp_path):
    robot = load_robot(_y_up(tmp_path), up_axis="auto")
    assert robot.up_axis == "y" and any("detected y up" in n for n in robot.load_notes)
    assert _group(robot) == "K4"
    z = load_robot(_write(tmp_path, "q.urdf", QUAD), up_axis="auto")
    assert z.up_axis == "z" and any("detected z up" in n for n in z.load_notes)


def test_up_axis_is_checked(tmp_path):
    with pytest.raises(ValueError, match="up_axis must be one of"):
        load_robot(_write(tmp_path, "q.urdf", QUAD), up_axis="w")
    with pytest.raises(ValueError, match="up_axis applies when a robot is loaded"):
        load_robot(load_robot(tmp_path / "q.urdf"), up_axis="y")


@pytest.mark.parametrize("argv", [["--up-axis", "y"], ["--up-axis", "-y"], ["--up-axis=-y"]])
def test_cli_up_axis(tmp_path, capsys, argv):
    assert main(["identify", str(_y_up(tmp_path)), "--no-progress", "--json", *argv]) == 0
    import json

    assert json.loads(capsys.readouterr().out)["group"] == "K4"


# ------------------------------------------------------------------ 7. one set of identification flags
IDENTIFY_FLAGS = {"--ignore-limits": [], "--q0": ["0,0"], "--spec": ["s.json"], "--kinetic": [],
                  "--subgroup": ["g_s"], "--threshold": ["0.3"], "--no-q0-search": [], "--up-axis": ["y"],
                  "--samples": ["8"], "--fixed-base": [], "--floating-base": [], "--no-progress": []}


@pytest.mark.parametrize("command", ["identify", "show", "view"])
@pytest.mark.parametrize("flag", list(IDENTIFY_FLAGS))
def test_every_identifying_command_takes_every_identification_flag(command, flag):
    args = vars(build_parser().parse_args([command, "solo", flag, *IDENTIFY_FLAGS[flag]]))
    default = vars(build_parser().parse_args([command, "solo"]))
    dest = flag.lstrip("-").replace("-", "_")
    dest = "floating_base" if dest in ("fixed_base", "floating_base") else dest
    assert args[dest] != default[dest]
    assert {k: v for k, v in args.items() if k != dest} == {k: v for k, v in default.items() if k != dest}


@pytest.mark.parametrize("flags", [["--up-axis", "y", "--subgroup", "g_s"], ["--up-axis", "y"],
                                   ["--kinetic", "--no-q0-search", "--ignore-limits"]])
def test_show_and_identify_with_the_same_flags_find_the_same_group(tmp_path, capsys, flags):
    import json

    pytest.importorskip("matplotlib")
    path = _y_up(tmp_path)
    assert main(["identify", str(path), "--json", "--no-progress", *flags]) == 0
    group = json.loads(capsys.readouterr().out)["group"]
    assert main(["show", str(path), "--out", str(tmp_path / "o.png"), "--no-progress", *flags]) == 0
    shown = re.search(r"G = (\S+) ", capsys.readouterr().out).group(1)
    assert shown == group


def test_a_spec_saved_with_an_up_axis_loads_the_robot_with_it(tmp_path):
    from morphsym.robots.spec import SpecError, load_spec, save_spec

    path = _y_up(tmp_path)
    sym = identify(load_robot(path, up_axis="y"))
    spec = save_spec(sym, tmp_path / "yup.json", robot_ref=str(path))
    again = load_spec(spec)
    assert again.up_axis == "y" and again.group.name == "K4"
    with pytest.raises(SpecError, match="up_axis='y'"):
        load_spec(spec, load_robot(path))


@pytest.mark.filterwarnings("ignore:.*gravity points along -z, but the up axis")  # the world turned on purpose
@pytest.mark.parametrize("up_axis", ["y", "-x"])
def test_mujoco_qpos_of_a_rotated_world_puts_the_bodies_where_pinocchio_does(tmp_path, up_axis):
    import mujoco
    import pinocchio as pin

    from morphsym.robots.mjcf import to_mujoco_qpos

    robot = load_robot(_write(tmp_path, "quad.xml", _mjcf()), up_axis=up_axis)
    quat = np.random.default_rng(1).normal(size=4)
    q = robot.full_q(robot.random_q_js(1, 0)[0], np.concatenate([[0.1, 0.2, 0.3], quat / np.linalg.norm(quat)]))
    d = pin.Data(robot.model)
    pin.forwardKinematics(robot.model, d, q)
    pin.updateFramePlacements(robot.model, d)
    mj = robot.mjmodel
    md = mujoco.MjData(mj)
    md.qpos[:] = to_mujoco_qpos(robot, q)
    mujoco.mj_kinematics(mj, md)
    R = robot.world_rotation
    for b in range(1, mj.nbody):
        fid = robot.model.getFrameId(mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_BODY, b), pin.FrameType.BODY)
        assert np.allclose(R.T @ d.oMf[fid].translation, md.xpos[b], atol=1e-12)


def test_mjcf_gravity_states_the_up_axis(tmp_path):
    # the MJCF quadruped written y-up, (x, y, z) -> (x, z, -y): lateral along z, legs hanging along -y
    leg = ('<body name="{n}" pos="{x} 0 {z}"><joint name="{n}_j" type="hinge" axis="0 0 -1"/>'
           '<geom type="capsule" fromto="0 0 0 0 -0.2 0" size="0.02" mass="0.5"/></body>')
    legs = "".join(leg.format(n=n, x=x, z=z) for n, x, z in
                   (("lf", .2, -.1), ("rf", .2, .1), ("lh", -.2, -.1), ("rh", -.2, .1)))
    text = ('<mujoco model="quad_y"><option gravity="0 -9.81 0"/><worldbody><body name="torso" pos="0 0.3 0">'
            f'<freejoint name="root"/><geom type="box" size="0.2 0.05 0.1" mass="5"/>{legs}</body></worldbody>'
            '</mujoco>')
    path = _write(tmp_path, "yup.xml", text)
    with pytest.warns(UserWarning, match="gravity points along -y"):
        robot = load_robot(path)
    assert _group(robot) != "K4"
    auto = load_robot(path, up_axis="auto")
    assert auto.up_axis == "y" and any("gravity" in n for n in auto.load_notes) and _group(auto) == "K4"
