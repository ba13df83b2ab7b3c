"""hdif.experiments.import_closure: imports read with ast, relative ones resolved against their package."""

import keyword

from hypothesis import given, settings
from hypothesis import strategies as st

from hdif.experiments import import_closure as ic

# Identifiers that are not keywords ("as", "if", ... cannot name a module).
NAME = st.from_regex(r"[a-z][a-z0-9_]{0,6}", fullmatch=True).filter(lambda n: not keyword.iskeyword(n))


@settings(deadline=None)  # no assertion on time: the machine is shared
@given(package=st.lists(NAME, min_size=1, max_size=4), data=st.data(), module=NAME, name=NAME)
def test_relative_imports_resolve_against_the_package(package, data, module, name):
    # `from ..m import n` inside package a.b.c means a.b.m (one dot: the package itself).
    level = data.draw(st.integers(1, len(package)))
    source = f"def g():\n    from {'.' * level}{module} import {name}\n"
    base = ".".join([*package[: len(package) - level + 1], module])
    assert ic.imported_names(source, ".".join(package)) == {base, f"{base}.{name}"}


def test_imports_anywhere_count_and_the_closure_follows_hdif_only(tmp_path):
    src = tmp_path / "src"
    for rel, text in {
        "hdif/__init__.py": "",
        "hdif/a.py": "import os\nimport numpy as np\n\nif True:\n    import hdif.b\n",
        "hdif/b.py": "class C:\n    def f(self):\n        from hdif.pkg.c import thing\n",
        "hdif/pkg/__init__.py": "",
        "hdif/pkg/c.py": "from . import d\nfrom hdif.msg import Generated\n",
        "hdif/pkg/d.py": "",
        "hdif/unused.py": "",
    }.items():
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        (src / rel).write_text(text)
    got = {p.relative_to(src).as_posix() for p in ic.closure(src, [src / "hdif/a.py"])}
    assert got == {
        "hdif/__init__.py",
        "hdif/a.py",
        "hdif/b.py",
        "hdif/pkg/__init__.py",
        "hdif/pkg/c.py",
        "hdif/pkg/d.py",
    }


def test_launched_scripts_are_the_packages_nodes_that_exist(tmp_path):
    (tmp_path / "launch").mkdir()
    (tmp_path / "scripts").mkdir()
    (tmp_path / "scripts" / "node_a").write_text("")
    (tmp_path / "launch" / "a.launch").write_text(
        '<launch><node pkg="hdif" type="node_a" name="a"/><node pkg="hdif" type="nodelet" name="n"/>'
        '<group><node pkg="other" type="node_a" name="o"/></group></launch>'
    )
    (tmp_path / "launch" / "broken.launch").write_text("<launch>")
    assert ic.launched_scripts(tmp_path) == [tmp_path / "scripts" / "node_a"]
