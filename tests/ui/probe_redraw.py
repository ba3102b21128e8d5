"""Development probe (not part of make test-ui): what a modal operator's tick costs in redraws."""

import json
import os
import sys
import time

import bpy

ARGS = sys.argv[sys.argv.index("--") + 1 :]
OUT = ARGS[0]
results = {}


class PROBE_OT_modal(bpy.types.Operator):
    bl_idname = "probe.modal"
    bl_label = "Probe"
    mode: bpy.props.StringProperty()

    def invoke(self, context, event):
        wm = context.window_manager
        self.log = []
        self.end = None
        self.n = 0
        self.timer = wm.event_timer_add(0.01, window=context.window)
        if "progress" in self.mode:
            wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        now = time.perf_counter()
        gap = 0 if self.end is None else now - self.end
        time.sleep(0.3)
        self.n += 1
        if "progress" in self.mode:
            context.window_manager.progress_update(self.n)
        if "status" in self.mode:
            context.workspace.status_text_set(f"tick {self.n}")
        if "header" in self.mode:
            context.area.header_text_set(f"tick {self.n}") if context.area else None
        self.log.append(gap)
        self.end = time.perf_counter()
        if self.n >= 8:
            context.window_manager.event_timer_remove(self.timer)
            if "progress" in self.mode:
                context.window_manager.progress_end()
            if "status" in self.mode:
                context.workspace.status_text_set(None)
            results[self.mode] = [round(g, 3) for g in self.log[1:]]
            return {"FINISHED"}
        return {"RUNNING_MODAL"}


bpy.utils.register_class(PROBE_OT_modal)
modes = ["none", "progress", "status", "progress+status"]


def steps():
    yield 2.0
    win = bpy.context.window_manager.windows[0]
    area = max((a for a in win.screen.areas if a.type == "VIEW_3D"), key=lambda a: a.width * a.height)
    region = next(r for r in area.regions if r.type == "WINDOW")
    for mode in modes:
        with bpy.context.temp_override(window=win, area=area, region=region):
            bpy.ops.probe.modal("INVOKE_DEFAULT", mode=mode)
        while mode not in results:
            yield 0.2
        yield 1.0
    with open(os.path.join(OUT, "results.json"), "w") as fh:
        json.dump({"checks": [{"check": "probe", "ok": True}], "measured": results}, fh, indent=1)
    bpy.ops.wm.quit_blender()


walk = steps()


def tick():
    try:
        return float(next(walk))
    except StopIteration:
        return None


bpy.app.timers.register(tick, first_interval=1.0)
