"""A minimal reader for the Interbotix `wx250s.urdf.xacro`: evaluates the xacro args,
properties, `${...}` expressions and `xacro:if/unless` blocks, and returns the links and
joints as plain data for the MJCF builder (robot.py)."""
from __future__ import annotations

import ast
import math
import operator
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

_XACRO = "{http://ros.org/wiki/xacro}"
_BINOPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
           ast.Div: operator.truediv, ast.Pow: operator.pow}
_UNOPS = {ast.USub: operator.neg, ast.UAdd: operator.pos, ast.Not: operator.not_}
_FUNCS = {"radians": math.radians, "degrees": math.degrees}


@dataclass
class Visual:
    mesh: str  # file name (no directory)
    xyz: np.ndarray  # (3,)
    rpy: np.ndarray  # (3,)
    scale: np.ndarray  # (3,)


@dataclass
class Inertial:
    xyz: np.ndarray  # (3,) centre of mass in the link frame
    rpy: np.ndarray  # (3,) orientation of the inertia axes
    mass: float
    inertia: np.ndarray  # (3, 3) in the inertial frame


@dataclass
class Link:
    name: str
    visuals: list[Visual] = field(default_factory=list)
    inertial: Inertial | None = None


@dataclass
class Joint:
    name: str
    type: str  # revolute | prismatic | fixed | continuous
    parent: str
    child: str
    xyz: np.ndarray
    rpy: np.ndarray
    axis: np.ndarray
    lower: float | None = None
    upper: float | None = None


@dataclass
class Robot:
    links: dict[str, Link]
    joints: list[Joint]

    def child_joints(self, link: str) -> list[Joint]:
        return [j for j in self.joints if j.parent == link]

    def root(self) -> str:
        children = {j.child for j in self.joints}
        roots = [name for name in self.links if name not in children]
        if len(roots) != 1:
            raise ValueError(f"URDF must have exactly one root link, found {roots}")
        return roots[0]


def _safe_eval(expr: str, names: dict[str, float]) -> float:
    def ev(node: ast.AST):
        if isinstance(node, ast.Expression):
            return ev(node.body)
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, ast.Name):
            if node.id not in names:
                raise ValueError(f"unknown xacro name '{node.id}' in '{expr}'")
            return names[node.id]
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            return _BINOPS[type(node.op)](ev(node.left), ev(node.right))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNOPS:
            return _UNOPS[type(node.op)](ev(node.operand))
        if isinstance(node, ast.Compare) and len(node.ops) == 1:
            ops = {ast.Eq: operator.eq, ast.NotEq: operator.ne}
            return ops[type(node.ops[0])](ev(node.left), ev(node.comparators[0]))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _FUNCS:
            return _FUNCS[node.func.id](*[ev(a) for a in node.args])
        raise ValueError(f"unsupported xacro expression '{expr}'")

    return ev(ast.parse(expr, mode="eval"))


class _Xacro:
    def __init__(self, args: dict[str, str]):
        self.args = dict(args)
        self.names: dict[str, object] = {"pi": math.pi, "True": True, "False": False}

    def text(self, value: str) -> str:
        value = re.sub(r"\$\(arg (\w+)\)", lambda m: self.args[m.group(1)], value)
        if value.startswith("${") and value.endswith("}") and value.count("${") == 1:
            return str(_safe_eval(value[2:-1], self.names))
        return re.sub(r"\$\{([^}]*)\}", lambda m: str(_safe_eval(m.group(1), self.names)), value)

    def truthy(self, value: str) -> bool:
        value = self.text(value).strip()
        if value.lower() in ("true", "1"):
            return True
        if value.lower() in ("false", "0", ""):
            return False
        return bool(_safe_eval(value, self.names))

    def expand(self, elem: ET.Element) -> list[ET.Element]:
        """Plain URDF elements (links, joints) under `elem`, with xacro resolved."""
        out: list[ET.Element] = []
        for child in elem:
            tag = child.tag
            if tag == f"{_XACRO}arg":
                self.args.setdefault(child.get("name"), child.get("default", ""))
            elif tag == f"{_XACRO}property":
                value = self.text(child.get("value"))
                try:
                    self.names[child.get("name")] = float(value)
                except ValueError:
                    self.names[child.get("name")] = value
            elif tag in (f"{_XACRO}if", f"{_XACRO}unless"):
                keep = self.truthy(child.get("value"))
                if keep == (tag == f"{_XACRO}if"):
                    out.extend(self.expand(child))
            elif tag in ("link", "joint"):
                resolved = ET.Element(tag, {k: self.text(v) for k, v in child.attrib.items()})
                _copy_tree(child, resolved, self)
                out.append(resolved)
        return out


def _copy_tree(src: ET.Element, dst: ET.Element, xacro: _Xacro) -> None:
    for sub in src:
        if not isinstance(sub.tag, str) or sub.tag.startswith(_XACRO):
            continue
        node = ET.SubElement(dst, sub.tag, {k: xacro.text(v) for k, v in sub.attrib.items()})
        _copy_tree(sub, node, xacro)


def _vec(elem: ET.Element | None, key: str, default: str = "0 0 0") -> np.ndarray:
    raw = default if elem is None else elem.get(key, default)
    return np.array([float(x) for x in raw.split()], dtype=np.float64)


def load_xacro(path: Path, **args: str) -> Robot:
    """Parse a (simple) xacro URDF file into links and joints, with default args."""
    root = ET.parse(path).getroot()
    xacro = _Xacro(args)
    links: dict[str, Link] = {}
    joints: list[Joint] = []
    for elem in xacro.expand(root):
        if elem.tag == "link":
            link = Link(elem.get("name"))
            for vis in elem.findall("visual"):
                mesh = vis.find("geometry/mesh")
                if mesh is None:
                    continue
                origin = vis.find("origin")
                link.visuals.append(Visual(
                    mesh=Path(mesh.get("filename")).name,
                    xyz=_vec(origin, "xyz"), rpy=_vec(origin, "rpy"),
                    scale=_vec(mesh, "scale", "1 1 1")))
            inertial = elem.find("inertial")
            if inertial is not None:
                origin, inertia = inertial.find("origin"), inertial.find("inertia")
                i = {k: float(inertia.get(k, "0")) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")}
                full = np.array([[i["ixx"], i["ixy"], i["ixz"]],
                                 [i["ixy"], i["iyy"], i["iyz"]],
                                 [i["ixz"], i["iyz"], i["izz"]]])
                link.inertial = Inertial(_vec(origin, "xyz"), _vec(origin, "rpy"),
                                         float(inertial.find("mass").get("value")), full)
            links[link.name] = link
        else:
            origin, limit = elem.find("origin"), elem.find("limit")
            joints.append(Joint(
                name=elem.get("name"), type=elem.get("type"),
                parent=elem.find("parent").get("link"), child=elem.find("child").get("link"),
                xyz=_vec(origin, "xyz"), rpy=_vec(origin, "rpy"),
                axis=_vec(elem.find("axis"), "xyz", "1 0 0"),
                lower=None if limit is None or "lower" not in limit.attrib else float(limit.get("lower")),
                upper=None if limit is None or "upper" not in limit.attrib else float(limit.get("upper")),
            ))
    return Robot(links, joints)
