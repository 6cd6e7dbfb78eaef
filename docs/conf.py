"""Sphinx configuration: the API reference (autodoc + numpydoc), the user docs (MyST) and the examples.

Build (warnings are errors, every cross-reference must resolve, no network)::

    python -m sphinx -W --keep-going -n -b html docs docs/_build/html

(``.ci/docs`` runs the same into a temporary folder.)  Needs the ``docs`` extra (``pip install -e ".[docs]"``)
and the extras whose modules the reference documents (``.[all,docs]``).

Cross-references.  Without network there is no intersphinx, so a name resolves the way Python resolves it
in the docstring's module (:func:`resolve_python_name`): ``ConfigError`` in a module that imports it is
:class:`postgrasp.errors.ConfigError`, ``pg.Planner`` is :class:`postgrasp.planner.Planner`.  A name that
is postgrasp's must then be documented (else a warning); a name of the standard library, NumPy or an optional
back-end is shown as plain code; a name Python cannot resolve is a warning.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import os
import re
import string
import sys
from pathlib import Path

from docutils import nodes
from docutils.statemachine import StringList
from sphinx import addnodes
from sphinx.transforms.post_transforms import SphinxPostTransform
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import make_refnode

logger = logging.getLogger("postgrasp.docs")
DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
# The tree's own sources, ahead of any installed postgrasp (the reference documents this checkout).
sys.path.insert(0, str(ROOT / "src"))

import postgrasp  # (after the path above)

try:  # registers postgrasp's environments now: ``import postgrasp.envs`` first would be circular
    import gymnasium  # noqa: F401
except ImportError:
    pass

project = "postgrasp"
author = "postgrasp developers"
copyright = "postgrasp developers"
release = version = postgrasp.__version__

extensions = ["sphinx.ext.autodoc", "numpydoc", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]
html_theme = "alabaster"
language = "en"

# The user docs (docs/*.md) stay plain Markdown read on GitHub; MyST renders them here.  Their links to
# headings (``#a-heading``) use GitHub's anchors, which MyST generates for headings up to level 4.
myst_heading_anchors = 4
myst_enable_extensions = ["dollarmath"]

# -- Every cross-reference must resolve -----------------------------------------------------------------------------
nitpicky = True

# -- autodoc + numpydoc -----------------------------------------------------------------------------------------------
# Every public name of a module, defined there (``__all__`` lists the re-exports of a package too; they are
# documented once, in their home module).
autodoc_default_options = {"members": True, "undoc-members": True, "ignore-module-all": True,
                           "member-order": "bysource", "show-inheritance": True}
autodoc_typehints = "signature"
autodoc_typehints_format = "short"
autodoc_preserve_defaults = True
add_module_names = False
numpydoc_show_class_members = False  # autodoc lists the members; numpydoc's autosummary tables would repeat them
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = True  # the types of Parameters/Returns sections are cross-references too
# numpydoc's defaults point at intersphinx targets (python:..., numpy:...); without intersphinx they are
# Python names, resolved like every other (builtins are shown as plain code).
numpydoc_xref_aliases = {name: name for name in (
    "None", "True", "False", "bool", "int", "float", "complex", "str", "bytes", "list", "tuple", "dict", "set",
    "frozenset", "object", "callable", "type")}
numpydoc_xref_aliases.update({"sequence": "collections.abc.Sequence", "iterable": "collections.abc.Iterable",
                              "mapping": "collections.abc.Mapping", "ndarray": "numpy.ndarray",
                              "dtype": "numpy.dtype", "Path": "pathlib.Path", "array_like": "numpy.typing.ArrayLike",
                              "array-like": "numpy.typing.ArrayLike", "SeedSequence": "numpy.random.SeedSequence",
                              "int64": "numpy.int64", "PathLike": "os.PathLike"})
# Words of numpydoc type strings ("ndarray, shape (A, M)", "float, optional", "sequence of int") that are prose.
numpydoc_xref_ignore = {
    "of", "or", "and", "optional", "default", "shape", "length", "the", "a", "an", "one", "each", "per",
    "in", "with", "same", "as", "from", "to", "by", "any", "every", "none", "if", "is", "not",
    "keyword-only", "positional-only", "all", "scalar", "number", "function", "floats", "lists", "returning",
    "order", "kind", "message", "name", "image",
} | set(string.ascii_letters)  # the dimensions of shapes: (A, M), (N, D)
numpydoc_validation_checks: set[str] = set()


# -- Python names, resolved in the docstring's module -----------------------------------------------------------------
def _lookup(scope, parts: list[str]):
    """(full name, object) of ``scope.<parts>`` as its home defines it, or None if Python does not resolve it.

    The object is :data:`_FIELD` for a dataclass field or annotation without a class-level value and
    :data:`_INSTANCE` for an attribute that the class's own code assigns (``self.name = ...``)."""
    home = scope.__name__ if inspect.ismodule(scope) else f"{scope.__module__}.{scope.__qualname__}"
    obj = scope
    for part in parts:
        if hasattr(obj, part):
            obj = getattr(obj, part)
        elif part in getattr(obj, "__annotations__", {}) or part in getattr(obj, "__dataclass_fields__", {}):
            obj = _FIELD
        elif inspect.isclass(obj) and _assigns(obj, part):
            return home, _INSTANCE
        else:
            return None
        if inspect.ismodule(obj):
            home = obj.__name__
        elif (inspect.isclass(obj) or inspect.isroutine(obj)) and hasattr(obj, "__qualname__") \
                and isinstance(getattr(obj, "__module__", None), str):
            home = f"{obj.__module__}.{obj.__qualname__}"
        else:
            home = f"{home}.{part}"
    return home, obj


_FIELD, _INSTANCE = object(), object()


def _assigns(cls, name: str) -> bool:
    """Whether the code of ``cls`` (or a base of postgrasp's) assigns the instance attribute ``name``."""
    for klass in cls.__mro__:
        if not klass.__module__.startswith("postgrasp"):
            continue
        try:
            src = inspect.getsource(klass)
        except (OSError, TypeError):
            continue
        if re.search(rf"\bself\.{re.escape(name)}\s*(:[^=]*)?=[^=]", src):
            return True
    return False


def _import_prefix(parts: list[str]):
    """The longest importable module prefix of ``parts`` and the rest."""
    for n in range(len(parts), 0, -1):
        try:
            return importlib.import_module(".".join(parts[:n])), parts[n:]
        except ImportError:  # not a module: a shorter prefix
            continue
    return None, parts


def _full_name(target: str, modname: str | None, clsname: str | None):
    """(full name, object) of ``target`` as Python resolves it in ``modname`` (in class ``clsname``), or None."""
    for prefix in ("python:", "numpy:", "np."):  # numpydoc's intersphinx-style targets; ``np.`` as imported
        if target.startswith(prefix):
            target = ("numpy." if prefix == "np." else "") + target[len(prefix):]
    target = target.strip("[]").split("[")[0]  # numpydoc splits "dict[str, float]" at its comma
    parts = target.split(".")
    scopes = []
    module = sys.modules.get(modname or "")
    if module is not None:
        if clsname:
            found = _lookup(module, clsname.split("."))
            if found and inspect.isclass(found[1]):
                scopes.append(found[1])
        scopes.append(module)
    scopes.append(importlib.import_module("builtins"))
    for scope in scopes:
        found = _lookup(scope, parts)
        if found:
            return found
    module, rest = _import_prefix(parts)
    return _lookup(module, rest) if module is not None else None


def _unique_suffix(dom, name: str) -> str | None:
    """The one documented postgrasp object whose name ends with ``.name``, or None."""
    found = [full for full, entry in dom.objects.items()
             if full.endswith("." + name) and full.startswith("postgrasp.") and not entry.aliased]
    return found[0] if len(found) == 1 else None


def resolve_python_name(app, env, node, contnode):
    """``missing-reference``: resolve a Python name as Python does in the docstring's module.

    A postgrasp name links to its documentation: an object to its own entry, an instance attribute to its
    class's; a module constant re-exported elsewhere (``pg.TERM_NAMES``) or a name imported for type
    checking only to the one documented object of that name.  Another library's name is plain code."""
    if node.get("refdomain") != "py":
        return None
    dom = env.get_domain("py")
    found = _full_name(node["reftarget"], node.get("py:module"), node.get("py:class"))
    if found is None:
        name = _unique_suffix(dom, node["reftarget"])  # e.g. imported under ``if TYPE_CHECKING:`` only
    else:
        name, obj = found
        if name.split(".")[0] != "postgrasp" or any(p.startswith("_") and not p.startswith("__")
                                                    for p in name.split(".")):
            # the standard library's, NumPy's, an optional back-end's, or a private name (a private base
            # class, ``postgrasp._gymhook``): plain code, no link
            return contnode
        plain = not (inspect.isclass(obj) or inspect.isroutine(obj) or inspect.ismodule(obj) or obj is _INSTANCE)
        if name not in dom.objects and plain:
            name = _unique_suffix(dom, name.rsplit(".", 1)[-1]) or name  # a re-exported constant
    entry = dom.objects.get(name) if name else None
    if entry is None:
        return None  # Python does not know it, or it is postgrasp's and undocumented: Sphinx warns
    return make_refnode(app.builder, node["refdoc"], entry.docname, entry.node_id, contnode, name)


class FolderLinks(SphinxPostTransform):
    """A user doc's link to a folder of reports (GitHub lists the folder) links to :doc:`api/reports` here.

    Runs just before MyST resolves its links (priority 9), which would warn about a folder."""

    default_priority = 8

    def run(self, **kwargs) -> None:
        """Replace the links to folders under docs/."""
        for node in list(self.document.findall(addnodes.pending_xref)):
            target = node.get("reftarget", "")
            if node.get("reftype") != "myst" or not target.endswith("/"):
                continue
            folder = (DOCS / node["refdoc"]).parent / target
            if folder.is_dir() and folder.resolve().is_relative_to(DOCS):
                contnode = node[0].deepcopy()
                node.replace_self(make_refnode(self.app.builder, node["refdoc"], "api/reports", "", contnode,
                                               "Study reports"))


# -- Directives: the public API table and the examples ----------------------------------------------------------------
class PublicApi(SphinxDirective):
    """``.. public-api::``: one row per name of ``postgrasp.__all__``, linked to its documentation."""

    def run(self) -> list[nodes.Node]:
        """The list of the public names."""
        lines = []
        for name in sorted(postgrasp.__all__, key=str.lower):
            obj = getattr(postgrasp, name)
            summary = (inspect.getdoc(obj) or "").split("\n\n")[0].replace("\n", " ") \
                if inspect.isclass(obj) or inspect.isroutine(obj) else ""
            lines.append(f"* :py:obj:`pg.{name} <postgrasp.{name}>`{' — ' + summary if summary else ''}")
        container = nodes.container()
        self.state.nested_parse(StringList(lines, source="postgrasp.__all__"), self.content_offset, container)
        return container.children


class ReportPages(SphinxDirective):
    """``.. report-pages::``: a toctree of the Markdown reports under docs/mujoco and docs/results, each
    titled by its path (many are tables without a heading)."""

    def run(self) -> list[nodes.Node]:
        """The toctree."""
        pages = sorted(p.relative_to(DOCS) for d in ("mujoco", "results") for p in (DOCS / d).rglob("*.md"))
        lines = [".. toctree::", "   :maxdepth: 1", ""] + [f"   {p} </{p.with_suffix('')}>" for p in pages]
        container = nodes.container()
        self.state.nested_parse(StringList(lines, source="docs"), self.content_offset, container)
        return container.children


class ExampleScript(SphinxDirective):
    """``.. example-script:: NAME.py``: the docstring of examples/NAME.py (plain text, as ``--help`` shows its
    first line), then its source."""

    required_arguments = 1

    def run(self) -> list[nodes.Node]:
        """The section of one example script."""
        name = self.arguments[0]
        path = ROOT / "examples" / name
        self.env.note_dependency(str(path))
        doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
        section = nodes.section(ids=[nodes.make_id(f"example-{name}")])
        section += nodes.title(text=name)
        section += nodes.literal_block(doc, doc)
        rel = os.path.relpath(path, Path(self.env.doc2path(self.env.docname)).parent)
        src = [f".. literalinclude:: {rel}", "   :language: python", f"   :caption: examples/{name}", ""]
        self.state.nested_parse(StringList(src, source=str(path)), self.content_offset, section)
        return [section]


def title_reports(app, docname: str, source: list[str]) -> None:
    """``source-read``: a report under docs/mujoco or docs/results that does not open with a heading gets its
    path as its title (the reports are written by the studies; many are tables alone)."""
    if "/" in docname and docname.split("/")[0] in ("mujoco", "results"):
        first = next((line for line in source[0].splitlines() if line.strip()), "")
        if not first.startswith("# "):
            source[0] = f"# {docname}.md\n\n{source[0]}"


#: Modules that are not part of the reference: the ``python -m postgrasp`` entry, a private hook, a deprecated alias.
UNDOCUMENTED_MODULES = {"postgrasp.__main__", "postgrasp._gymhook", "postgrasp.io.mcaplog"}


def check_every_module(app, env) -> None:
    """``env-check-consistency``: every module of the package has its section in docs/api (a warning if not)."""
    import pkgutil

    documented = set(env.get_domain("py").modules)
    found = {m.name for m in pkgutil.walk_packages(postgrasp.__path__, "postgrasp.")} | {"postgrasp"}
    for name in sorted(found - documented - UNDOCUMENTED_MODULES):
        logger.warning("module %s is in no page of docs/api (add an automodule section)", name)


def setup(app):
    """Register the resolver and the directives."""
    app.connect("missing-reference", resolve_python_name)
    app.connect("source-read", title_reports)
    app.connect("env-check-consistency", check_every_module)
    app.add_post_transform(FolderLinks)
    app.add_directive("public-api", PublicApi)
    app.add_directive("example-script", ExampleScript)
    app.add_directive("report-pages", ReportPages)
    return {"parallel_read_safe": True}
