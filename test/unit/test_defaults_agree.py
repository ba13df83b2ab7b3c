"""One source per default: the places that state a setting's default agree with its source.

cfg/MppiController.cfg is the source of every reconfigurable MPPI parameter. The nodelet's
defaults come from it (dynamic_reconfigure generates them), config/hdif.yaml is what the launch
files load over them, and the C++ core's structs (MppiConfig, FusionConfig, LethalConfig) carry
their own defaults for callers without ROS (the gtests, the benchmarks). The three are read here
from the files themselves, without ROS or a build, and every disagreement is reported with the
parameter's name and the three values.

The costmap node's in-code `p("name", default)` fallbacks are pinned against config/costmap.yaml
the same way, and the one setting both YAML files carry (`unknown_cost`) must match.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
CFG = ROOT / "cfg" / "MppiController.cfg"
HDIF_YAML = ROOT / "config" / "hdif.yaml"
COSTMAP_YAML = ROOT / "config" / "costmap.yaml"
COSTMAP_NODE = ROOT / "src" / "hdif" / "ros" / "costmap_node.py"
HEADERS = {
    "MppiConfig": ROOT / "include" / "hdif" / "mppi.hpp",
    "FusionConfig": ROOT / "include" / "hdif" / "fusion.hpp",
    "LethalConfig": ROOT / "include" / "hdif" / "lethal.hpp",
}

# cfg name -> (C++ struct, field) where the C++ name differs or the field lives elsewhere.
CPP_FIELD = {
    "use_learned_cost": ("FusionConfig", "use_learned"),
    "speed_aware": ("FusionConfig", "use_speed_layers"),
    "lethal_height": ("LethalConfig", "height_threshold"),
    "lethal_inflation_radius": ("LethalConfig", "inflation_radius"),
    "ground_window": ("LethalConfig", "ground_window"),
}
# Enumerations: the cfg's string -> the C++ enumerator.
CPP_ENUM = {
    "map_cost": {"per_step": "MapCost::kPerStep", "per_distance": "MapCost::kPerDistance"},
    "unknown_model": {
        "constant": "UnknownModel::kConstant",
        "expected": "UnknownModel::kExpected",
        "ray": "UnknownModel::kRay",
    },
    "learned_floor": {"none": "LearnedFloor::kNone", "quantile": "LearnedFloor::kQuantile"},
}
# Parameters the launch files leave to a derived value: hdif.yaml omits them on purpose.
YAML_UNSET = {
    # unset = half the robot width + 0.25 m, from the robot profile (docs/nodelet.md)
    "lethal_inflation_radius",
}


def cfg_defaults(text: str) -> dict[str, object]:
    """Each `<group>.add(name, type, level, description, default, ...)` call's name and default."""
    out: dict[str, object] = {}
    for node in ast.walk(ast.parse(text)):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "add"):
            continue
        if len(node.args) < 5:
            raise ValueError(f"cfg line {node.lineno}: add() without a default")
        name = ast.literal_eval(node.args[0])
        if name in out:
            raise ValueError(f"cfg: parameter {name!r} added twice")
        out[name] = ast.literal_eval(node.args[4])
    return out


_FIELD = re.compile(r"^\s*(?:[\w:<>]+\s+)+(\w+)\s*=\s*([^;]+);")


def struct_defaults(text: str, struct: str) -> dict[str, str]:
    """`type name = value;` lines of `struct <struct> { ... };` (top level of the struct only)."""
    start = re.search(rf"^struct {struct} \{{", text, re.M)
    if start is None:
        raise ValueError(f"struct {struct} not found")
    out: dict[str, str] = {}
    depth = 0
    for line in text[start.end() :].splitlines():
        code = line.split("//")[0]
        if depth == 0 and code.strip().startswith("}"):
            break
        if depth == 0:
            m = _FIELD.match(code)
            if m and "(" not in m.group(1):
                out[m.group(1)] = m.group(2).strip()
        depth += code.count("{") - code.count("}")
    return out


def cpp_value(text: str) -> object:
    """A C++ default literal as Python: true/false, numbers (1e6, 2.0f), enumerators as written."""
    if text in ("true", "false"):
        return text == "true"
    if re.fullmatch(r"[-+]?[0-9]+", text):
        return int(text)
    number = text.rstrip("fF") if re.fullmatch(r"[-+0-9.eE]+[fF]?", text) else None
    if number is not None:
        return float(number)
    if text.startswith('"') and text.endswith('"'):
        return text[1:-1]
    return text


def same(a: object, b: object) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return abs(float(a) - float(b)) <= 1e-12 * max(1.0, abs(float(a)))
    return a == b


def cpp_defaults() -> dict[str, dict[str, str]]:
    return {s: struct_defaults(p.read_text(), s) for s, p in HEADERS.items()}


def cpp_default_for(name: str, cfg: dict[str, object], cpp: dict[str, dict[str, str]]):
    """The C++ default of cfg parameter `name` in the cfg's terms, or None when no struct has it."""
    struct, field = CPP_FIELD.get(name, (None, name))
    structs = [struct] if struct else ["MppiConfig", "FusionConfig"]
    for s in structs:
        if field in cpp[s]:
            raw = cpp[s][field]
            if name in CPP_ENUM:
                back = {v: k for k, v in CPP_ENUM[name].items()}
                return back.get(raw, raw)
            return cpp_value(raw)
    return None


def cfg_in_cpp_terms(name: str, value: object, cfg: dict[str, object]) -> object:
    # The cfg's 0 = "the target speed"; MppiConfig has no such sentinel and holds the speed itself.
    if name == "map_cost_reference_speed" and value == 0.0:
        return cfg["target_speed"]
    return value


def mppi_disagreements(hdif_yaml: Path = HDIF_YAML) -> list[str]:
    cfg = cfg_defaults(CFG.read_text())
    section = yaml.safe_load(hdif_yaml.read_text())["mppi_controller"]
    cpp = cpp_defaults()
    problems = []
    for name, value in cfg.items():
        in_yaml = section.get(name, "<absent>")
        in_cpp = cpp_default_for(name, cfg, cpp)
        yaml_ok = (name in YAML_UNSET and name not in section) or (name in section and same(value, in_yaml))
        cpp_ok = in_cpp is None or same(cfg_in_cpp_terms(name, value, cfg), in_cpp)
        if not (yaml_ok and cpp_ok):
            problems.append(f"{name}: cfg {value!r}, hdif.yaml {in_yaml!r}, C++ {in_cpp!r}")
    return problems


def test_cfg_parser_reads_every_group_and_rejects_a_missing_default():
    cfg = cfg_defaults(CFG.read_text())
    assert cfg["horizon"] == 50 and cfg["map_cost"] == "per_step" and cfg["use_learned_cost"] is True
    assert "local_map_timeout" in cfg  # the last group
    with pytest.raises(ValueError, match="without a default"):
        cfg_defaults('g.add("x", int_t, 0, "no default")')
    with pytest.raises(ValueError, match="added twice"):
        cfg_defaults('g.add("x", int_t, 0, "d", 1)\ng.add("x", int_t, 0, "d", 2)')


def test_struct_parser_reads_top_level_fields_only():
    text = """struct Other { int a = 9; };
struct S {
  int a = 1;  // comment = 3
  double b = 2.5f;
  MapCost c = MapCost::kPerStep;
  struct Inner {
    int d = 4;
  };
  void f() const { int e = 5; }
  std::string s = "x";
};"""
    fields = struct_defaults(text, "S")
    assert fields == {"a": "1", "b": "2.5f", "c": "MapCost::kPerStep", "s": '"x"'}
    assert cpp_value(fields["b"]) == 2.5 and cpp_value("true") is True and cpp_value('"x"') == "x"


def test_every_cfg_default_has_a_cpp_counterpart_where_the_core_takes_it():
    cpp = cpp_defaults()
    cfg = cfg_defaults(CFG.read_text())
    found = {n for n in cfg if cpp_default_for(n, cfg, cpp) is not None}
    # Settings the core's structs carry; a rename in a header must not silently drop them from the check.
    for name in ("samples", "horizon", "temperature", "map_cost", "unknown_cost", "use_learned_cost", "lethal_height"):
        assert name in found, name


def test_mppi_defaults_agree_between_cfg_hdif_yaml_and_the_cpp_structs():
    problems = mppi_disagreements()
    assert not problems, "defaults disagree:\n  " + "\n  ".join(problems)


def test_mppi_check_names_the_parameter_and_its_three_values(tmp_path):
    changed = tmp_path / "hdif.yaml"
    changed.write_text(HDIF_YAML.read_text().replace("horizon: 50", "horizon: 60", 1))
    assert mppi_disagreements(changed) == ["horizon: cfg 50, hdif.yaml 60, C++ 50"]


def node_defaults(text: str) -> dict[str, object]:
    """The literal defaults of the costmap node's `p("name", default)` calls."""
    out: dict[str, object] = {}
    for node in ast.walk(ast.parse(text)):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "p"):
            continue
        if len(node.args) != 2:
            continue
        name = ast.literal_eval(node.args[0])
        try:
            value = ast.literal_eval(node.args[1])
        except ValueError:
            continue  # a computed default (e.g. the method from the model type): no literal to pin
        if name in out and out[name] != value:
            raise ValueError(f"costmap_node: {name!r} has two defaults, {out[name]!r} and {value!r}")
        out[name] = value
    return out


def test_costmap_node_defaults_agree_with_costmap_yaml():
    node = node_defaults(COSTMAP_NODE.read_text())
    config = yaml.safe_load(COSTMAP_YAML.read_text())
    # Read from the file, not assumed: the check must cover the settings that matter.
    for name in ("rate", "speeds", "unknown_cost", "max_points", "odom_wait", "fill_from"):
        assert name in node and name in config, name
    problems = [
        f"{name}: costmap_node.py {node[name]!r}, costmap.yaml {config[name]!r}"
        for name in sorted(set(node) & set(config))
        if not isinstance(config[name], dict) and not same(node[name], config[name])
    ]
    assert not problems, "costmap_node defaults disagree:\n  " + "\n  ".join(problems)


def test_node_default_parser_rejects_two_defaults_for_one_name():
    assert node_defaults('p("a", 1)\np("a", 1)\np("m", x or "y")') == {"a": 1}
    with pytest.raises(ValueError, match="two defaults"):
        node_defaults('p("a", 1)\np("a", 2)')


def test_unknown_cost_is_one_value_in_both_yaml_files():
    costmap = yaml.safe_load(COSTMAP_YAML.read_text())["unknown_cost"]
    controller = yaml.safe_load(HDIF_YAML.read_text())["mppi_controller"]["unknown_cost"]
    assert same(costmap, controller), f"unknown_cost: costmap.yaml {costmap!r}, hdif.yaml {controller!r}"


def cpp_string_list(text: str, name: str) -> list[str]:
    """The strings of `const std::vector<std::string> <name> = {...};`."""
    m = re.search(rf"std::vector<std::string> {name} = \{{([^}}]*)\}};", text)
    if m is None:
        raise ValueError(f"{name} not found")
    return re.findall(r'"([^"]*)"', m.group(1))


def test_cpp_robot_loader_allows_the_keys_of_the_python_schema():
    from hdif.sim import robot

    glue = (ROOT / "src" / "nodelets" / "mppi_glue.cpp").read_text()
    sections = cpp_string_list(glue, "kRobotSections")
    kinematics = cpp_string_list(glue, "kRobotKinematicsKeys")
    assert sorted(sections) == sorted({"name", "description"} | set(robot._SCHEMA))
    assert sorted(kinematics) == sorted(robot._SCHEMA["kinematics"])
    with pytest.raises(ValueError, match="kMissing"):
        cpp_string_list(glue, "kMissing")
