"""make test-ui, inside Blender: the first hour of a user, in a real window, by simulated events.

    blender --factory-startup --enable-event-simulate --python tests/ui/run_ui.py -- OUT ZIP

Run by scripts/ui_blender.sh (Xvfb on the host, Debian trixie's Blender 4.3 in its root). A
timer walks the steps of ``steps()``, each a generator that sends events to the window the way
Blender's own tests/python/ui_simulate do (``window.event_simulate``) and yields the seconds
to let Blender process them: install the extension zip, press N over the viewport and open the
FFMG tab, click Add Spherical Mirror, Cast Rays and Run Foil (found in the sidebar by hovering
and Ctrl+C, which copies a button's Python command), stop the running foil with Esc, undo it
with Ctrl+Z, run it again to its end, and click Render Video (Return in its file browser).

Each step checks what Blender reports (``ui.reports_to_textblock``) and the scene, and asks the
host for a screenshot (Blender's own is black under Xvfb): it writes OUT/requests/NAME and
waits for OUT/ui/NAME.png, which the host takes with ImageMagick's ``import -window root``.
Pixels of the screenshots are checked too (the foil's blue in the viewport). Everything is
written to OUT/results.json: the checks, the reports, and the modal run's measured pacing
(Blender's share of the wall time, the ticks, how long Esc took to be answered); the host
script fails on any failed check or a missing file. No check is on time.
"""

from __future__ import annotations

import json
import os
import sys
import time
import traceback

import bpy

ARGS = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
OUT, ZIP = ARGS[0], ARGS[1]
SHOTS = os.path.join(OUT, "ui")
REQUESTS = os.path.join(OUT, "requests")
MODULE = "bl_ext.user_default.ffmg"
RESULTS = {"checks": [], "reports": [], "measured": {}, "screenshots": []}
T0 = time.perf_counter()
EVENTS = []  # the main window's event generator, once made


def log(message):
    print(f"ui [{time.perf_counter() - T0:6.1f} s] {message}", flush=True)


def check(name, ok, detail=""):
    RESULTS["checks"].append({"check": name, "ok": bool(ok), "detail": str(detail)})
    log(("ok    " if ok else "FAIL  ") + name + (f" ({detail})" if detail else ""))
    return bool(ok)


# -- events -------------------------------------------------------------------------------------


class Events:
    """Mouse and keys for one window, in window pixels (origin bottom left)."""

    def __init__(self, window):
        self.window = window
        self.x, self.y = window.width // 2, window.height // 2

    def move(self, x, y):
        self.x, self.y = int(x), int(y)
        self.window.event_simulate(type="MOUSEMOVE", value="NOTHING", x=self.x, y=self.y)

    def key(self, kind, ctrl=False, shift=False, unicode=None):
        held = [m for m, on in (("LEFT_CTRL", ctrl), ("LEFT_SHIFT", shift)) if on]
        for m in held:
            self.window.event_simulate(type=m, value="PRESS", ctrl=ctrl, shift=shift, x=self.x, y=self.y)
        self.window.event_simulate(
            type=kind, value="PRESS", ctrl=ctrl, shift=shift, unicode=unicode, x=self.x, y=self.y
        )
        self.window.event_simulate(type=kind, value="RELEASE", ctrl=ctrl, shift=shift, x=self.x, y=self.y)
        for m in reversed(held):
            self.window.event_simulate(type=m, value="RELEASE", x=self.x, y=self.y)

    def wheel(self, kind):
        self.window.event_simulate(type=kind, value="PRESS", x=self.x, y=self.y)

    def click(self, x, y):
        self.move(x, y)
        self.window.event_simulate(type="LEFTMOUSE", value="PRESS", x=self.x, y=self.y)
        self.window.event_simulate(type="LEFTMOUSE", value="RELEASE", x=self.x, y=self.y)


def wait_until(condition, timeout=30.0, step=0.1):
    """Yield until ``condition()`` is true or ``timeout`` seconds passed; the generator returns it."""
    end = time.perf_counter() + timeout
    while time.perf_counter() < end:
        if condition():
            return True
        yield step
    return bool(condition())


# -- what Blender shows ---------------------------------------------------------------------------


def main_window():
    return bpy.context.window_manager.windows[0]


def view3d(window):
    area = max((a for a in window.screen.areas if a.type == "VIEW_3D"), key=lambda a: a.width * a.height)
    regions = {r.type: r for r in area.regions}
    return area, regions["WINDOW"], regions["UI"]


def info_area(window):
    """The Info editor showing Blender's reports (the timeline's area, turned into one at the start)."""
    infos = [a for a in window.screen.areas if a.type == "INFO"]
    if infos:
        return infos[0]
    area = min((a for a in window.screen.areas if a.type == "DOPESHEET_EDITOR"), key=lambda a: a.height)
    area.type = "INFO"
    return area


def reports(window):
    """Blender's reports so far, as text: every line of the Info editor, copied as Info's Ctrl+C does."""
    area = info_area(window)
    region = next(r for r in area.regions if r.type == "WINDOW")
    wm = bpy.context.window_manager
    wm.clipboard = ""
    with bpy.context.temp_override(window=window, screen=window.screen, area=area, region=region):
        bpy.ops.info.select_all(action="SELECT")
        bpy.ops.info.report_copy()
        bpy.ops.info.select_all(action="DESELECT")
    return wm.clipboard


def new_reports(window, seen):
    lines = reports(window).splitlines()
    fresh = lines[seen[0] :]
    seen[0] = len(lines)
    RESULTS["reports"].extend(fresh)
    return "\n".join(fresh)


def screenshot(name):
    """Ask the host for a screenshot of the X screen; the generator returns its path (or None)."""
    path = os.path.join(SHOTS, f"{name}.png")
    if os.path.exists(path):
        os.remove(path)
    # Let Blender draw what the last events changed: a panel that grew opens over a few redraws,
    # and with simulated events Blender redraws only when something happens.
    if EVENTS:
        events = EVENTS[0]
        for dx in (1, -1, 1, -1, 0):
            events.move(events.x + dx, events.y)
            yield 0.15
    yield 0.5
    with open(os.path.join(REQUESTS, name), "w") as fh:
        fh.write(name)
    yield 0.3
    ok = yield from wait_until(lambda: os.path.exists(path) and not os.path.exists(os.path.join(REQUESTS, name)), 10)
    RESULTS["screenshots"].append(f"{name}.png")
    check(f"screenshot {name}.png taken from the host", ok)
    return path if ok else None


def pixels(path, window, area):
    """The screenshot's pixels inside ``area`` as (H, W, 3) floats in [0, 1], rows top to bottom."""
    import numpy as np

    image = bpy.data.images.load(path)
    w, h = image.size
    px = np.empty(w * h * 4, dtype=np.float32)
    image.pixels.foreach_get(px)
    bpy.data.images.remove(image)
    rgb = px.reshape(h, w, 4)[::-1, :, :3]  # Blender's images are bottom to top
    # The window fills the X screen from its top left corner; areas are in window pixels from the bottom.
    top = window.height - (area.y + area.height)
    return rgb[top : top + area.height, area.x : area.x + area.width]


def blue_share(rgb):
    """Share of pixels showing the foil's blue (blue clearly above red and green)."""
    b = rgb[:, :, 2]
    return float(((b > rgb[:, :, 0] + 0.12) & (b > rgb[:, :, 1] + 0.02)).mean())


def open_tab(events, region, category):
    """Click down the sidebar's tab strip (its right edge) until ``category`` is the active tab."""
    x = region.x + region.width - 10
    for y in range(region.y + region.height - 30, region.y + 10, -20):
        if region.active_panel_category == category:
            return True
        events.click(x, y)
        yield 0.3
    return region.active_panel_category == category


def find_button(events, region, command, step=10):
    """Hover down the sidebar pressing Ctrl+C until the button whose Python command starts with
    ``command`` is under the mouse, scrolling the sidebar down a page at a time when it is
    further down; the generator returns (x, y) or None."""
    wm = bpy.context.window_manager
    x = region.x + int(0.3 * region.width)  # the left button of a row of two, or a full-width one
    events.move(x, region.y + region.height // 2)
    for _ in range(15):  # from the top of the sidebar
        events.wheel("WHEELUPMOUSE")
    yield 0.5
    for _page in range(10):  # the sidebar runs to several pages once rays, alignment and wave results show
        for y in range(region.y + region.height - 12, region.y + 8, -step):
            wm.clipboard = ""
            events.move(x, y)
            yield 0.05
            events.key("C", ctrl=True)
            yield 0.05
            if wm.clipboard.startswith(command):
                return x, y
        for _ in range(6):
            events.wheel("WHEELDOWNMOUSE")
        yield 0.5
    return None


def click_button(events, region, command, label):
    xy = yield from find_button(events, region, command)
    if not check(f"the sidebar shows {label}", xy is not None, command):
        raise RuntimeError(f"no button {command}")
    events.click(*xy)
    yield 0.3
    return xy


# -- the steps ------------------------------------------------------------------------------------


def steps():
    prefs = bpy.context.preferences
    prefs.view.show_splash = False
    prefs.view.smooth_view = 0
    prefs.view.use_save_prompt = False
    prefs.filepaths.use_auto_save_temporary_files = False
    window = main_window()
    yield 1.0
    result = bpy.ops.extensions.package_install_files(filepath=ZIP, repo="user_default", enable_on_install=True)
    check("the extension zip installs and enables", result == {"FINISHED"} and hasattr(bpy.types.Scene, "ffmg"))
    foil_run = sys.modules[f"{MODULE}.operators.foil_run"]
    frames = sys.modules[f"{MODULE}.operators.frames"]
    info_area(window)
    yield 0.5
    events = Events(window)
    EVENTS.append(events)
    seen = [len(reports(window).splitlines())]
    area, region, sidebar = view3d(window)
    space = area.spaces.active

    # A first start (a new HOME) shows the splash's quick setup: Continue, as a new user does.
    yield from screenshot("00-start")
    events.move(window.width // 2, window.height // 2)
    yield 0.2
    events.key("ESC")
    yield 0.5
    # The factory scene's cube is selected: Delete over the viewport, as a user clears the stage.
    events.move(region.x + region.width // 2, region.y + region.height // 2)
    yield 0.2
    events.key("DEL")
    ok = yield from wait_until(lambda: "Cube" not in bpy.data.objects, 5)
    check("Delete over the viewport removes the default cube", ok)
    # The sidebar: N over the viewport, then its FFMG tab.
    yield 0.2
    if space.show_region_ui:  # some start-up files show it already
        events.key("N")
        yield 0.5
    events.key("N")
    yield 0.5
    check("N over the viewport opens the sidebar", space.show_region_ui)
    yield from screenshot("00-n")
    sidebar = view3d(window)[2]
    yield from open_tab(events, sidebar, "FFMG")
    check("the sidebar's FFMG tab is open", sidebar.active_panel_category == "FFMG")
    yield from screenshot("01-sidebar")

    # Add Mirror.
    yield from click_button(events, sidebar, "bpy.ops.ffmg.add_mirror(shape='SPHERICAL'", "Add Spherical Mirror")
    ok = yield from wait_until(
        lambda: bpy.context.active_object is not None and "ffmg_mirror" in bpy.context.active_object
    )
    check("Add Spherical Mirror makes the active mirror", ok)
    yield from screenshot("02-mirror")

    # Cast Rays (fewer rays and a coarser grid than the defaults, as the demo).
    scene = bpy.context.scene
    scene.ffmg.ray_count, scene.ffmg.grid_resolution = 50_000, 32
    yield 0.3
    yield from click_button(events, sidebar, "bpy.ops.ffmg.cast_rays(", "Cast Rays")
    ok = yield from wait_until(lambda: "ffmg_focal_body_of" in (bpy.context.active_object or {}), 60)
    text = new_reports(window, seen)
    check("Cast Rays reports what it traced", ok and "Traced 50,000 rays" in text, text.strip()[-200:])
    cloud = bpy.context.active_object
    yield 0.5
    shot = yield from screenshot("03-focal-body")
    # The redo panel (Adjust Last Operation, bottom left): opened, its labels must not be cut.
    hud = next((r for r in area.regions if r.type == "HUD" and r.width > 1), None)
    if check("Cast Rays offers its redo panel", hud is not None):
        events.click(hud.x + 30, hud.y + hud.height - 12)
        yield 1.0
        yield from screenshot("03-redo-panel")
        hud = next((r for r in area.regions if r.type == "HUD" and r.width > 1), None)
        RESULTS["measured"]["redo_panel_px"] = [hud.width, hud.height] if hud else None
        events.click(hud.x + 30, hud.y + hud.height - 12) if hud else None
        yield 0.5
    framed = _framed_share(cloud, area, region)
    RESULTS["measured"]["focal_body_view_share"] = framed
    check("after Cast Rays the focal body fills the view (Frame Selected)", framed > 0.3, f"{framed:.2f} of its width")

    # Run Foil in the window: modal, progress shown, Esc stops it and keeps the foil. The limit is
    # far beyond what the foil does before Esc (200 iterations can take under 7 s in the window).
    esc_limit = 2000
    scene.ffmg.deformation_max_iterations = esc_limit
    aa = bpy.context.preferences.system.viewport_aa
    yield from click_button(events, sidebar, "bpy.ops.ffmg.run_foil(", "Run Foil")
    ok = yield from wait_until(lambda: "FFMG Foil (running)" in bpy.data.objects, 60)
    check("Run Foil runs modally and shows the running foil", ok)
    yield 3.0
    shot = yield from screenshot("04-foil-running")
    if shot:
        share = blue_share(pixels(shot, window, area))
        check("while it runs, the viewport shows the foil", share > 0.002, f"{share:.4f} of the viewport blue")
    running = foil_run._FoilModal.last_pacer
    iteration_before_esc = None if running is None else len(running.log)
    events.move(region.x + region.width // 2, region.y + region.height // 2)
    sent = time.perf_counter()
    events.key("ESC")
    ok = yield from wait_until(lambda: _foil() is not None, 60)
    foil = _foil()
    text = new_reports(window, seen)
    check("Esc stops the foil and keeps it", ok and "stopped" in text and "kept" in text, text.strip()[-200:])
    if foil is not None:
        k = foil["ffmg_iterations"]
        check(
            "the kept foil plays back: one frame per iteration done",
            0 < k < esc_limit and frames.frame_count(foil) == k + 1,  # shape keys or a tension foil's meshes
            k,
        )
    check("the viewport's anti-aliasing preference is back", bpy.context.preferences.system.viewport_aa == aa, aa)
    pacer = foil_run._FoilModal.last_pacer
    if pacer is not None and foil_run._FoilModal.last_escape is not None:
        _measure(pacer, foil_run._FoilModal.last_escape - sent, iteration_before_esc)
    yield 0.5
    shot = yield from screenshot("05-foil-stopped")
    if shot:
        share = blue_share(pixels(shot, window, area))
        RESULTS["measured"]["foil_blue_share"] = share
        check("the stopped foil shows in its blue", share > 0.01, f"{share:.4f} of the viewport blue")

    # Ctrl+Z removes the foil.
    events.move(region.x + region.width // 2, region.y + region.height // 2)
    yield 0.2
    events.key("Z", ctrl=True)
    ok = yield from wait_until(lambda: _foil() is None, 20)
    check("Ctrl+Z removes the foil", ok)
    check("the focal body survives the undo", any("ffmg_focal_body_of" in o for o in bpy.data.objects))
    yield from screenshot("06-undone")

    # Run Foil to its end, then Render Video through its file browser.
    cloud = next(o for o in bpy.data.objects if "ffmg_focal_body_of" in o)
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.object.select_all(action="DESELECT")
    cloud.select_set(True)
    bpy.context.view_layer.objects.active = cloud
    scene = bpy.context.scene
    scene.ffmg.deformation_max_iterations = 40
    yield 0.5
    sidebar = view3d(window)[2]
    yield from click_button(events, sidebar, "bpy.ops.ffmg.run_foil(", "Run Foil")
    # the tension foil (the default membrane) takes 1-3 s an iteration on this cloud
    ok = yield from wait_until(lambda: _foil() is not None, 300)
    text = new_reports(window, seen)
    check("Run Foil runs to its end in the window", ok and "iteration 40" in text, text.strip()[-200:])
    pacer = foil_run._FoilModal.last_pacer
    if pacer is not None:
        RESULTS["measured"]["full_run"] = _pacing(pacer)
    yield from screenshot("07-foil")
    scene.render.resolution_x, scene.render.resolution_y = 320, 240
    before = (scene.render.engine, scene.camera, len(bpy.data.objects))
    home = os.environ["HOME"]
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.wm.save_as_mainfile(filepath=os.path.join(home, "ui.blend"))  # Render Video offers ui.mp4 beside it
    yield 0.5
    sidebar = view3d(window)[2]
    yield from click_button(events, sidebar, "bpy.ops.ffmg.render_video(engine='WORKBENCH')", "Render Video")
    windows = bpy.context.window_manager.windows
    ok = yield from wait_until(
        lambda: len(windows) > 1 or any(a.type == "FILE_BROWSER" for a in window.screen.areas), 20
    )
    check("Render Video asks where to write the video (a file browser)", ok)
    yield 1.0
    yield from screenshot("08-file-browser")
    browser = windows[-1] if len(windows) > 1 else window
    browser_events = Events(browser)
    browser_events.move(browser.width // 2, browser.height // 2)
    yield 0.3
    browser_events.key("RET")
    video = os.path.join(home, "ui.mp4")
    ok = yield from wait_until(lambda: os.path.exists(video) and "Rendered" in reports(window), 300)
    text = new_reports(window, seen)
    check("Render Video writes the MP4 and reports it", ok and "the scene is as it was" in text, text.strip()[-240:])
    if os.path.exists(video):
        RESULTS["measured"]["video_bytes"] = os.path.getsize(video)
    after = (scene.render.engine, scene.camera, len(bpy.data.objects))
    check("Render Video leaves the scene as it was", before == after, f"{before} → {after}")
    yield 0.5
    yield from screenshot("09-rendered")


def _foil():
    return next((o for o in bpy.data.objects if "_ffmg" in o), None)


def _framed_share(obj, area, region):
    """The share of the viewport's width the object's vertices span on screen."""
    import numpy as np
    from bpy_extras.view3d_utils import location_3d_to_region_2d
    from mathutils import Vector

    rv3d = area.spaces.active.region_3d
    m = obj.matrix_world
    co = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", co)
    pts = co.reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    corners = [m @ Vector((x, y, z)) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    xy = [location_3d_to_region_2d(region, rv3d, c) for c in corners]
    xs = [p.x for p in xy if p is not None]
    ys = [p.y for p in xy if p is not None]
    if not xs:
        return 0.0
    return max((max(xs) - min(xs)) / region.width, (max(ys) - min(ys)) / region.height)


def _pacing(pacer):
    log_ = pacer.log
    gaps = [g for _, _, g, _ in log_[1:]]
    refresh_gaps = [log_[i + 1][2] for i in range(len(log_) - 1) if log_[i][3]]
    cheap_gaps = [log_[i + 1][2] for i in range(len(log_) - 1) if not log_[i][3]]
    compute = [end - start for start, end, _, _ in log_]
    return {
        "ticks": len(log_),
        "redraw_share": round(pacer.redraw_share(), 3),
        "compute_per_tick_s": round(sum(compute) / len(compute), 3) if compute else None,
        "mean_gap_s": round(sum(gaps) / len(gaps), 3) if gaps else None,
        "gap_after_refresh_s": round(sum(refresh_gaps) / len(refresh_gaps), 3) if refresh_gaps else None,
        "gap_without_refresh_s": round(sum(cheap_gaps) / len(cheap_gaps), 3) if cheap_gaps else None,
        "refreshes": sum(1 for *_, r in log_ if r),
        "wall_s": round(log_[-1][1] - log_[0][0], 2) if log_ else None,
    }


def _measure(pacer, escape_s, ticks_before):
    RESULTS["measured"]["stopped_run"] = _pacing(pacer)
    RESULTS["measured"]["escape_answered_s"] = round(escape_s, 3)


def finish(failed_with=None):
    if failed_with is not None:
        check("the steps ran to the end", False, failed_with)
    RESULTS["seconds"] = round(time.perf_counter() - T0, 1)
    with open(os.path.join(OUT, "results.json"), "w") as fh:
        json.dump(RESULTS, fh, indent=2)
    log(f"{sum(c['ok'] for c in RESULTS['checks'])} passed, {sum(not c['ok'] for c in RESULTS['checks'])} failed")
    bpy.ops.wm.quit_blender()


def run():
    os.makedirs(SHOTS, exist_ok=True)
    os.makedirs(REQUESTS, exist_ok=True)
    walk = steps()

    def tick():
        try:
            delay = next(walk)
        except StopIteration:
            finish()
            return None
        except Exception:
            traceback.print_exc()
            finish(traceback.format_exc().strip().splitlines()[-1])
            return None
        return float(delay or 0.0)

    bpy.app.timers.register(tick, first_interval=0.5)


run()
