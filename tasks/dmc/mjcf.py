"""The mirrors' MJCF: dm_control's suite models, written beside this module.

``python -m mjrl.tasks.dmc.mjcf`` regenerates every file from the installed
dm_control; tests/test_mirrors_dmc_suite.py checks that the committed files
equal what it generates. Each file is the suite's model (the XML file, or for
cartpole/swimmer/manipulator the string the suite's ``_make_model`` /
``make_model`` builds for the benchmarking task) with its ``./common``
includes inlined, plus at most these edits:

* a per-episode target that dm_control moves by editing the *model* in
  ``initialize_episode`` (reacher, finger, fish, swimmer: ``geom_pos`` /
  ``site_pos``; manipulator: ``body_pos``/``body_quat``) becomes a body on
  goal joints (slides at the world origin, plus a hinge for the manipulator's
  target angle), so the target is part of the state (``qpos``), drawn where
  it is, and moved by nothing: the body weighs 1e-6 kg with gravity
  compensated (``gravcomp="1"``), has no colliding geometry that dm_control's
  does not, and sits after every suite body, so the suite's ``qpos``/``qvel``
  are the first ``nq``/``nv`` entries. The target's qpos is its world
  position (and angle), exactly the numbers dm_control writes into the model;
* cheetah: ``settotalmass="14"`` (deprecated in MuJoCo 4) is dropped and applied
  after compiling instead (`mjrl.task.Task.total_mass`), as for half-cheetah.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
INCLUDE = re.compile(r'^[ \t]*<include file="\./common/(\w+)\.xml"/>[ \t]*$', re.MULTILINE)
GOAL_INERTIAL = '<inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>'
GOAL_COMMENT = "<!-- mjrl: the per-episode target on goal joints (see tasks/dmc/mjcf.py) -->"
X, Y, Z = (("target_x", "slide", "1 0 0"), ("target_y", "slide", "0 1 0"),
           ("target_z", "slide", "0 0 1"))


def _goal_joints(names_axes: list[tuple[str, str, str]], indent: str) -> str:
    return "".join(f'{indent}<joint name="{name}" type="{kind}" axis="{axis}" damping="0" '
                   f'stiffness="0" armature="0" limited="false"/>\n'
                   for name, kind, axis in names_axes)


def _goal_body(name: str, joints: list[tuple[str, str, str]], children: list[str],
               indent: str = "    ") -> str:
    inner = indent + "  "
    return (f"{indent}{GOAL_COMMENT}\n"
            f'{indent}<body name="{name}" gravcomp="1">\n'
            f"{inner}{GOAL_INERTIAL}\n"
            + _goal_joints(joints, inner)
            + "".join(f"{inner}{child}\n" for child in children)
            + f"{indent}</body>\n")


def _replace_once(text: str, old: str, new: str) -> str:
    if text.count(old) != 1:
        raise ValueError(f"expected exactly one {old!r} in the suite's MJCF")
    return text.replace(old, new)


def _suite_source(domain: str) -> str:
    from dm_control.suite import common

    if domain == "swimmer6":
        return _pretty(_suite_module("swimmer")._make_model(6))
    if domain == "swimmer15":
        return _pretty(_suite_module("swimmer")._make_model(15))
    if domain == "manipulator":
        xml, _ = _suite_module("manipulator").make_model(use_peg=False, insert=False)
        return _pretty(xml)
    if domain == "cartpole":
        xml = _suite_module("cartpole")._make_model(1)
        return xml.decode() if isinstance(xml, bytes) else xml
    xml = common.read_model(f"{domain}.xml")
    return xml.decode() if isinstance(xml, bytes) else xml


def _suite_module(name: str):
    import importlib

    return importlib.import_module(f"dm_control.suite.{name}")


def _pretty(xml: bytes | str) -> str:
    """An lxml-built suite model, re-indented one element per line."""
    from lxml import etree

    root = etree.fromstring(xml.encode() if isinstance(xml, str) else xml,
                            etree.XMLParser(remove_blank_text=True))
    return etree.tostring(root, pretty_print=True).decode()


def _inline_common(text: str) -> str:
    from dm_control.suite import common

    def inline(match: re.Match) -> str:
        name = match.group(1)
        body = common.ASSETS[f"./common/{name}.xml"]
        body = body.decode() if isinstance(body, bytes) else body
        body = re.sub(r"<!--.*?-->\s*", "", body, flags=re.DOTALL)  # the file's own comment
        inner = body.strip()
        inner = inner[len("<mujoco>"):-len("</mujoco>")].strip("\n")
        return f"<!-- inlined from dm_control/suite/common/{name}.xml -->\n{inner}"

    return INCLUDE.sub(inline, text)


def _edit(domain: str, text: str) -> tuple[str, str]:
    """The mirror's edits of one model; returns (text, what was edited)."""
    if domain == "cheetah":
        return (_replace_once(text, '  <compiler settotalmass="14"/>\n\n', ""),
                'without the deprecated <compiler settotalmass="14"/> (applied after compiling)')
    if domain == "reacher":
        old = '    <geom name="target" pos="0 0 .01" material="target" type="sphere" size=".05"/>\n'
        new = _goal_body("target", [X, Y], [old.strip()])
        return _replace_once(text, old, new), "with the target geom on goal joints"
    if domain == "finger":
        old = '    <site name="target" type="sphere" size=".03" pos="0 0 .4" material="target"/>\n'
        new = _goal_body("target", [X, Z], [old.strip().replace(' pos="0 0 .4"', "")])
        return _replace_once(text, old, new), "with the target site on goal joints"
    if domain == "fish":
        old = '    <geom name="target" type="sphere" pos="0 .4 .1" size=".04" material="target"/>\n'
        body = _goal_body("target", [X, Y, Z], [old.strip().replace(' pos="0 .4 .1"', "")])
        text = _replace_once(text, old, "")
        return (_replace_once(text, "  </worldbody>\n", body + "  </worldbody>\n"),
                "with the target geom on goal joints")
    if domain.startswith("swimmer"):
        geom = '<geom name="target" type="sphere" pos="1 1 .05" size=".1" material="target"/>'
        light = '<light name="target_light" diffuse="1 1 1" pos="1 1 1.5"/>'
        text = _replace_once(text, f"    {geom}\n    {light}\n", "")
        body = _goal_body("target", [X, Y],
                          [geom.replace('pos="1 1 .05"', 'pos="0 0 .05"'),
                           light.replace('pos="1 1 1.5"', 'pos="0 0 1.5"')])
        return (_replace_once(text, "  </worldbody>\n", body + "  </worldbody>\n"),
                "with the target geom and light on goal joints")
    if domain == "manipulator":
        old = '    <body name="target_ball" pos=".4 .001 .4" childclass="ghost">\n'
        inner = "      "
        new = (f"    {GOAL_COMMENT}\n"
               '    <body name="target_ball" pos="0 .001 0" childclass="ghost" gravcomp="1">\n'
               f"{inner}{GOAL_INERTIAL}\n"
               + _goal_joints([X, Z, ("target_y", "hinge", "0 1 0")], inner))
        return _replace_once(text, old, new), "with the target body on goal joints"
    return text, ""


FILES = {  # file name -> the suite's domain model it is built from
    "acrobot.xml": "acrobot", "ball_in_cup.xml": "ball_in_cup", "cartpole.xml": "cartpole",
    "cheetah.xml": "cheetah", "finger.xml": "finger", "fish.xml": "fish", "hopper.xml": "hopper",
    "humanoid.xml": "humanoid", "manipulator.xml": "manipulator", "pendulum.xml": "pendulum",
    "point_mass.xml": "point_mass", "reacher.xml": "reacher", "swimmer6.xml": "swimmer6",
    "swimmer15.xml": "swimmer15", "walker.xml": "walker",
}


def generate(file_name: str) -> str:
    """The text of one mirror MJCF, built from the installed dm_control."""
    domain = FILES[file_name]
    source = {"swimmer6": "swimmer.py: _make_model(6)", "swimmer15": "swimmer.py: _make_model(15)",
              "manipulator": "manipulator.py: make_model(use_peg=False, insert=False)",
              "cartpole": "cartpole.xml"}.get(domain, f"{domain}.xml")
    text, edits = _edit(domain, _inline_common(_suite_source(domain)))
    what = "; ".join(x for x in ("its ./common includes inlined", edits) if x)
    if domain in ("swimmer6", "swimmer15", "manipulator"):
        what += "; the generated XML re-indented"
    header = f"<!-- dm_control suite/{source} with {what}; otherwise verbatim. -->\n"
    return header + text.lstrip("\n")


def main(argv: list[str] | None = None) -> int:
    for name in FILES:
        (HERE / name).write_text(generate(name))
        print(f"wrote {HERE / name}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
