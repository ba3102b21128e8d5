"""A stand-in for Blender's UILayout (there is no window in the bpy module) that records what a
panel draws and checks it as Blender would fail to show it:

* ``prop(data, name)`` of a property ``data`` does not have, and ``operator(idname)`` of an
  operator that is not registered, raise (so a panel that skipped them quietly, or drew them,
  fails the test);
* setting an operator button's property that the operator does not have raises;
* every ``label`` is measured with Blender's own UI font (``blf``, 11 px at the default scale)
  against the width it gets in the sidebar at its default width, through boxes, splits and rows.

``draw(panel_cls, context)`` returns the entries: ("label", text), ("prop", name),
("operator", idname, text) and ("set", name, value).
"""

from __future__ import annotations

import blf
import bpy

# The sidebar's default width (UI_SIDEBAR_PANEL_WIDTH) less the panel's margins, in pixels at the
# default UI scale; a box takes BOX_PAD on each side, an icon ICON, and a label's text keeps TEXT_PAD.
SIDEBAR_CONTENT = 200
BOX_PAD = 6
ICON = 20
TEXT_PAD = 6
FONT_SIZE = 11


def text_width(text: str) -> float:
    blf.size(0, FONT_SIZE)
    return blf.dimensions(0, text)[0]


class TooWide(AssertionError):
    pass


class _Props:
    def __init__(self, log, idname):
        object.__setattr__(self, "_log", log)
        module, name = idname.split(".")
        rna = getattr(getattr(bpy.ops, module), name).get_rna_type()
        object.__setattr__(self, "_names", {p.identifier for p in rna.properties})

    def __setattr__(self, name, value):
        assert name in self._names, f"the operator has no property {name!r}"
        self._log.append(("set", name, value))


class Layout:
    def __init__(self, log, width=SIDEBAR_CONTENT, split=None):
        object.__setattr__(self, "log", log)
        object.__setattr__(self, "width", width)
        object.__setattr__(self, "_split", split)  # [factor, children so far] of a split
        object.__setattr__(self, "_row", None)

    def __setattr__(self, name, value):  # enabled, use_property_split, alert, ...
        pass

    def _child_width(self):
        if self._split is not None:
            factor, n = self._split
            self._split[1] += 1
            return self.width * (factor if n == 0 else 1 - factor)
        return self.width

    def column(self, **kwargs):
        return Layout(self.log, self._child_width())

    def row(self, **kwargs):
        return Layout(self.log, self._child_width())

    def grid_flow(self, **kwargs):
        return Layout(self.log, self._child_width())

    def box(self):
        return Layout(self.log, self._child_width() - 2 * BOX_PAD)

    def split(self, factor=0.5, **kwargs):
        return Layout(self.log, self._child_width(), split=[factor, 0])

    def label(self, text="", icon="NONE", **kwargs):
        width = self._child_width() - (ICON if icon != "NONE" else 0) - TEXT_PAD
        need = text_width(text)
        if need > width:
            raise TooWide(f"the label {text!r} needs {need:.0f} px but gets {width:.0f} in the sidebar")
        self.log.append(("label", text))

    def prop(self, data, name, **kwargs):
        self._child_width()
        if not hasattr(data, name):
            raise AttributeError(f"{type(data).__name__} has no property {name!r}")
        self.log.append(("prop", name))

    def operator(self, idname, text=None, **kwargs):
        self._child_width()
        module, name = idname.split(".")
        assert hasattr(bpy.types, f"{module.upper()}_OT_{name}"), f"{idname} is not registered"
        self.log.append(("operator", idname, text))
        return _Props(self.log, idname)

    def menu(self, *args, **kwargs):
        self.log.append(("menu", args))

    def template_list(self, *args, **kwargs):
        self.log.append(("template_list", args[0]))

    def template_icon(self, icon_value=0, scale=1.0):
        self.log.append(("icon", icon_value, scale))

    def separator(self, **kwargs):
        pass


def draw(panel_cls, context=None):
    """What ``panel_cls.draw`` draws for ``context`` (default: bpy.context); None if it does not poll."""
    context = context or bpy.context
    if hasattr(panel_cls, "poll") and not panel_cls.poll(context):
        return None
    log = []
    panel_cls.draw(type("Panel", (), {"layout": Layout(log)})(), context)
    return log


def labels(log):
    return [entry[1] for entry in log if entry[0] == "label"]
