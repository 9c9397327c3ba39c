//! The pages in real headless chromium: the projection view draws the scene as the original did
//! and the keyboard baseline moves the attractor on screen; the dashboard shows the server's
//! refusals next to the control that caused them. Screenshots go to the artifacts folder.

use std::time::Duration;

use fantoccini::key::Key;
use serde_json::{Value, json};
use softbci_core::experiment::graz::{CueClass, GrazConfig, GrazEvent, GrazKind, GrazSchedule};
use softbci_e2e::browser::{Browser, rest};
use softbci_e2e::{Console, TOKEN};

const WAIT: Duration = Duration::from_secs(15);
/// The default planner step, m (0.2 mm).
const STEP_M: f64 = 0.0002;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Reads, in one synchronous script (no redraw in between), the drawn frame and the canvas
/// pixels where things must be for a view with `mirror_x` / `base_at_top`. The positions come
/// from the test's own transform (spec §(d): the original's 400 px square, centred, scaled to
/// the shorter side), not from the page's, which is only compared with it.
fn probe(mirror_x: bool, base_at_top: bool) -> String {
    format!(
        "const EXPECT = {{ mirror_x: {mirror_x}, base_at_top: {base_at_top} }};\n{}",
        PROBE_BODY
    )
}

const PROBE_BODY: &str = r#"
const h = window.softbciProjection, c = document.getElementById('view');
const ctx = c.getContext('2d');
const rgb = (p) => Array.from(ctx.getImageData(Math.floor(p[0]), Math.floor(p[1]), 1, 1).data.slice(0, 3));
const f = h.lastFrame, s = h.scene;
const side = Math.min(c.width, c.height), ox = (c.width - side) / 2, oy = (c.height - side) / 2;
const k = side / 400, ppm = side / (2 * 0.098);
const mine = (p) => [ox + side / 2 + (EXPECT.mirror_x ? -1 : 1) * p[0] * ppm,
                     EXPECT.base_at_top ? oy + p[1] * ppm : oy + side - p[1] * ppm];
const off = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1]);
const at = mine(f.attractor_m), ee = mine(f.robot.ee_m), goal = f.goal_m && mine(f.goal_m);
// Workspace interior: grid points inside the polygon (2 px from its edge) and clear of
// everything drawn over it.
const ws = (s.view.polynomial_workspace ? s.workspace_polynomial_m : s.workspace_m).map(mine);
const path = new Path2D();
ws.forEach((p, i) => (i ? path.lineTo(p[0], p[1]) : path.moveTo(p[0], p[1])));
path.closePath();
const segs = [];
for (const rod of f.robot.rods_m) {
  const q = rod.map(mine);
  for (let i = 1; i < q.length; i++) segs.push([q[i - 1], q[i]]);
}
const dseg = (p, [a, b]) => {
  const dx = b[0] - a[0], dy = b[1] - a[1];
  const t = Math.max(0, Math.min(1, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy || 1)));
  return Math.hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy);
};
const plat = mine(f.robot.platform_center_m);
const platR = 0.5 * Math.hypot(...s.robot.platform_size_m) * ppm + 2;
let inside = 0, grey = 0;
const xs = ws.map((p) => p[0]), ys = ws.map((p) => p[1]);
for (let u = Math.min(...xs); u <= Math.max(...xs); u += 3) {
  for (let v = Math.min(...ys); v <= Math.max(...ys); v += 3) {
    const p = [u, v];
    if (![[0, 0], [2, 0], [-2, 0], [0, 2], [0, -2]].every(([a, b]) => ctx.isPointInPath(path, u + a, v + b))) continue;
    if (off(p, ee) < 11 * k + 2) continue;
    if (Math.max(Math.abs(u - at[0]), Math.abs(v - at[1])) < 13.5 * k + 2) continue;
    if (goal && off(p, goal) < 16 * k + 2) continue;
    if (off(p, plat) < platR) continue;
    if (segs.some((sg) => dseg(p, sg) < 9 * k + 2)) continue;
    inside += 1;
    const c = rgb(p);
    if (c[0] === 70 && c[1] === 70 && c[2] === 70) grey += 1;
  }
}
// The active-axis double arrow at (25, 25) px of the square, 15 px each way.
const a0 = [ox + 25 * k, oy + 25 * k], l = 9 * k;
return {
  width: c.width, height: c.height, k, ppm,
  pageK: h.scale(), pagePpm: h.ppm(),
  // How far the page's own transform is from the test's, px.
  pageOff: Math.max(off(h.attractorPx(), at), off(h.eePx(), ee), goal ? off(h.goalPx(), goal) : 0),
  viewport: [Math.round(innerWidth * devicePixelRatio), Math.round(innerHeight * devicePixelRatio)],
  corner: rgb([1, 1]), farCorner: rgb([c.width - 2, c.height - 2]),
  rods: f.robot.rods_m.map((r) => rgb(mine(r[Math.floor(r.length / 2)]))),
  // Where the rods leave the base: v of their first points, px.
  rodBaseV: f.robot.rods_m.map((r) => mine(r[0])[1]), eeV: ee[1],
  ee: rgb(ee),
  // Inside the 27 px square, outside the 11 px end-effector disc drawn over it.
  attractorCorner: rgb([at[0] + 12 * k, at[1] + 12 * k]),
  goal: goal && [rgb(goal), rgb([goal[0] + 13 * k, goal[1]]), rgb([goal[0], goal[1] - 13 * k])],
  axis: { along_x: [rgb([a0[0] + l, a0[1]]), rgb([a0[0] - l, a0[1]])],
          along_y: [rgb([a0[0], a0[1] + l]), rgb([a0[0], a0[1] - l])] },
  inside, grey,
  // Nothing else on screen: every visible element other than the canvas.
  others: [...document.body.querySelectorAll('*')].filter((e) => e !== c && e.tagName !== 'SCRIPT'
    && getComputedStyle(e).display !== 'none').map((e) => e.id || e.tagName),
};
"#;

/// The attractor as drawn: base frame (m), canvas px, keys sent so far, active axis.
const ATTRACTOR: &str = r#"
const h = window.softbciProjection;
return { m: h.lastFrame.attractor_m, px: h.attractorPx(), sent: h.keysSent, axis: h.lastFrame.axis,
         t: h.lastFrame.t_secs };
"#;

/// Draws an attractor-only frame at x and x + 0.2 mm with the page's own renderer on a 400×400
/// canvas (the original's size, k = 1) and returns the x centroids of the green channel: the
/// sub-pixel step must move it by 0.2 mm × 2040.8 px/m ≈ 0.41 px.
const SUBPIXEL: &str = r#"
const done = arguments[arguments.length - 1];
import('/js/view.js').then(({ drawView }) => {
  const s = window.softbciProjection.scene;
  const scene = { ...s, workspace_m: [], workspace_polynomial_m: [] };
  const c = document.createElement('canvas');
  c.width = 400; c.height = 400;
  const ctx = c.getContext('2d');
  const centroid = (x) => {
    drawView(ctx, 400, 400, scene, { attractor_m: [x, 0.15], robot: null, goal_m: null, axis: null });
    const d = ctx.getImageData(0, 0, 400, 400).data;
    let m = 0, mx = 0;
    for (let i = 0; i < 400 * 400; i++) { const g = d[4 * i + 1]; m += g; mx += g * (i % 400); }
    return mx / m;
  };
  done([centroid(0.0), centroid(0.0002)]);
}, (e) => done(String(e)));
"#;

fn close(a: &[i64], b: [i64; 3], tol: i64) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

fn rgb(v: &Value) -> Vec<i64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_i64().unwrap())
        .collect()
}

async fn hold(b: &Browser, key: Key, ms: u64) {
    b.press(key, Duration::from_millis(ms)).await;
}

/// Waits until every key POST has been answered and a frame newer than that has been drawn.
async fn settled(b: &Browser, after_t: f64) -> Value {
    b.wait_for(
        "the keys to be answered",
        WAIT,
        "return window.softbciProjection.keysInFlight === 0;",
    )
    .await;
    // Two snapshots later the Engine has applied every answered key.
    let t0 = f(&b.eval(ATTRACTOR).await["t"]).max(after_t);
    newer_frame(b, t0).await;
    b.eval(ATTRACTOR).await
}

/// Waits for a frame drawn more than 0.05 s after `t0`.
async fn newer_frame(b: &Browser, t0: f64) {
    b.wait_for(
        "a newer frame",
        WAIT,
        &format!("return window.softbciProjection.lastFrame.t_secs > {t0} + 0.05;"),
    )
    .await;
}

/// Space switches the active axis to y; waits until the projection shows it.
async fn space_to_axis_y(b: &Browser) {
    hold(b, Key::Space, 0).await;
    b.wait_for(
        "axis y",
        WAIT,
        "return window.softbciProjection.lastFrame.axis === 'y';",
    )
    .await;
}

/// A console with `overlay` and no participant (nothing but the keys moves the attractor), a
/// goal shown, and the projection page open with the operator's token in its storage.
async fn open_projection(overlay: &str, goal_m: [f64; 2]) -> (Console, Browser) {
    let rig = Console::start(&format!("[sources]\nparticipant = \"none\"\n{overlay}")).await;
    let base = format!("http://{}", rig.addr);
    let b = Browser::start(900, 700).await;
    // The token the dashboard's login leaves in this origin's storage.
    b.goto(&format!("{base}/")).await;
    b.eval(&format!(
        "localStorage.setItem('softbci.token', {TOKEN:?}); return true;"
    ))
    .await;
    put_ok(&rig, "/api/setpoint", json!({ "goal_m": goal_m })).await;
    b.goto(&format!("{base}/projection")).await;
    b.wait_for(
        "the robot and the goal drawn",
        WAIT,
        "const h = window.softbciProjection; return Boolean(h && h.framesDrawn > 0 && h.lastFrame && h.lastFrame.robot && h.lastFrame.goal_m);",
    )
    .await;
    (rig, b)
}

/// `PUT path body` with the operator token; asserts 200.
async fn put_ok(rig: &Console, path: &str, body: Value) {
    let (s, r) = rest(rig.addr, "PUT", path, Some(body)).await;
    assert_eq!(s, 200, "PUT {path}: {r}");
}

/// Keyboard mode on, the attractor well inside the workspace at (0, 0.15) m; waits until the
/// page has both.
async fn keyboard_on(rig: &Console, b: &Browser) {
    put_ok(rig, "/api/attractor", json!({"attractor_m": [0.0, 0.15]})).await;
    put_ok(rig, "/api/keyboard", json!({"enabled": true})).await;
    b.wait_for(
        "keyboard mode active in the page",
        WAIT,
        "const h = window.softbciProjection; return h.keyboardActive && Math.abs(h.lastFrame.attractor_m[1] - 0.15) < 1e-9;",
    )
    .await;
}

/// Checks the drawn scene (spec §(d)) for a view with `mirror_x` / `base_at_top`; returns the
/// probe.
async fn check_scene(b: &Browser, mirror_x: bool, base_at_top: bool) -> Value {
    let p = b.eval(&probe(mirror_x, base_at_top)).await;
    let (w, h) = (f(&p["width"]), f(&p["height"]));
    assert_eq!(
        (w, h),
        (f(&p["viewport"][0]), f(&p["viewport"][1])),
        "the canvas fills the window"
    );
    assert!(w >= 800.0 && h >= 500.0, "{w}×{h}");
    // The original's 400 px image maps to the shorter side, and the page agrees.
    assert!((f(&p["k"]) - w.min(h) / 400.0).abs() < 1e-9, "{p}");
    assert!((f(&p["pageK"]) - f(&p["k"])).abs() < 1e-9, "{p}");
    assert!((f(&p["pagePpm"]) - f(&p["ppm"])).abs() < 1e-9, "{p}");
    assert!(f(&p["pageOff"]) < 1e-6, "the page's transform: {p}");
    assert!(
        close(&rgb(&p["corner"]), [0, 0, 0], 0),
        "black background: {p}"
    );
    assert!(
        close(&rgb(&p["farCorner"]), [0, 0, 0], 0),
        "black background: {p}"
    );
    for rod in p["rods"].as_array().unwrap() {
        assert!(close(&rgb(rod), [0, 0, 255], 8), "rods blue: {p}");
    }
    // The robot hangs from the top edge of the square (or stands on the bottom one).
    let oy = (h - w.min(h)) / 2.0;
    let base_v = if base_at_top { oy } else { oy + w.min(h) };
    for v in p["rodBaseV"].as_array().unwrap() {
        assert!((f(v) - base_v).abs() < 2.0, "rods start at the base: {p}");
    }
    let ee_below_base = f(&p["eeV"]) > base_v;
    assert_eq!(ee_below_base, base_at_top, "orientation: {p}");
    assert!(
        close(&rgb(&p["ee"]), [255, 255, 255], 8),
        "end effector white: {p}"
    );
    assert!(
        close(&rgb(&p["attractorCorner"]), [3, 128, 82], 8),
        "attractor green: {p}"
    );
    for g in p["goal"].as_array().unwrap() {
        assert!(close(&rgb(g), [255, 0, 0], 8), "goal red: {p}");
    }
    let (inside, grey) = (f(&p["inside"]), f(&p["grey"]));
    assert!(inside >= 50.0, "enough workspace probed: {p}");
    assert!(grey / inside >= 0.99, "workspace grey (70,70,70): {p}");
    // The page's own e-stop (every page has one) is the only element beside the scene.
    assert_eq!(
        p["others"],
        json!(["page-estop"]),
        "nothing but the scene and the e-stop on screen"
    );
    p
}

/// The active-axis arrow as drawn: along `axis` white both ways, across it black.
fn check_axis_arrow(p: &Value, axis: &str) {
    let (on, off) = if axis == "x" {
        ("along_x", "along_y")
    } else {
        ("along_y", "along_x")
    };
    for px in p["axis"][on].as_array().unwrap() {
        assert!(
            close(&rgb(px), [255, 255, 255], 8),
            "axis {axis}: double arrow {on}: {p}"
        );
    }
    for px in p["axis"][off].as_array().unwrap() {
        assert!(
            close(&rgb(px), [0, 0, 0], 0),
            "axis {axis}: nothing {off}: {p}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn projection_honours_a_standing_unmirrored_view_and_its_arrow_keys() {
    // Base +x to the right, the robot standing on the bottom edge (base +y up).
    let (rig, b) = open_projection(
        "[view]\nmirror_x = false\nbase_at_top = false\n",
        [-0.05, 0.17],
    )
    .await;
    let view = b.eval("return window.softbciProjection.scene.view;").await;
    assert_eq!(
        (&view["mirror_x"], &view["base_at_top"]),
        (&json!(false), &json!(false)),
        "{view}"
    );
    let p = check_scene(&b, false, false).await;
    check_axis_arrow(&p, "x");
    b.screenshot("projection-standing-unmirrored").await;

    keyboard_on(&rig, &b).await;
    let ppm = f(&p["ppm"]);
    // Right arrow: right on this screen, which is base +x here.
    let a0 = b.eval(ATTRACTOR).await;
    hold(&b, Key::Right, 0).await;
    let a1 = settled(&b, f(&a0["t"])).await;
    let n = f(&a1["sent"]) - f(&a0["sent"]);
    assert!(n >= 1.0, "{a0} → {a1}");
    let dx_m = f(&a1["m"][0]) - f(&a0["m"][0]);
    assert!((dx_m - n * STEP_M).abs() < 1e-9, "Δx {dx_m} m for {n} keys");
    let du = f(&a1["px"][0]) - f(&a0["px"][0]);
    assert!(
        (du - n * STEP_M * ppm).abs() < 1e-6,
        "moved right by {du} px"
    );
    // Axis y: up arrow is up on this screen, base +y when the robot stands.
    space_to_axis_y(&b).await;
    let a2 = b.eval(ATTRACTOR).await;
    hold(&b, Key::Up, 0).await;
    let a3 = settled(&b, f(&a2["t"])).await;
    let n = f(&a3["sent"]) - f(&a2["sent"]);
    assert!(n >= 1.0, "{a2} → {a3}");
    let dy_m = f(&a3["m"][1]) - f(&a2["m"][1]);
    assert!((dy_m - n * STEP_M).abs() < 1e-9, "Δy {dy_m} m for {n} keys");
    let dv = f(&a3["px"][1]) - f(&a2["px"][1]);
    assert!((dv + n * STEP_M * ppm).abs() < 1e-6, "moved up by {dv} px");
    b.assert_no_js_errors("/projection").await;
    b.close().await;
    rig.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn projection_draws_the_scene_and_arrow_keys_move_the_attractor_on_screen() {
    let (rig, b) = open_projection("", [0.05, 0.17]).await;
    let p = check_scene(&b, true, true).await;
    assert_eq!(b.eval(ATTRACTOR).await["axis"], "x");
    check_axis_arrow(&p, "x");
    b.screenshot("projection-scene").await;

    keyboard_on(&rig, &b).await;
    let a0 = b.eval(ATTRACTOR).await;
    assert_eq!(a0["axis"], "x", "{a0}");
    let ppm = f(&p["ppm"]);

    // A 0.2 mm step is visible: the renderer does not round to whole pixels.
    let c = b.eval_async(SUBPIXEL).await;
    let (c0, c1) = (f(&c[0]), f(&c[1]));
    let expected = -STEP_M * 400.0 / (2.0 * 0.098); // mirrored: +x is left on screen
    assert!(
        ((c1 - c0) - expected).abs() < 0.02,
        "0.2 mm moves the drawn attractor by {} px, expected {expected}",
        c1 - c0
    );

    // One tap: one step.
    hold(&b, Key::Right, 0).await;
    let a1 = settled(&b, f(&a0["t"])).await;
    let n1 = f(&a1["sent"]) - f(&a0["sent"]);
    assert!(n1 >= 1.0, "a tap sends a key: {a1}");
    let dx_m = f(&a1["m"][0]) - f(&a0["m"][0]);
    // mirror_x: screen right is base −x.
    assert!(
        (dx_m + n1 * STEP_M).abs() < 1e-9,
        "Δx {dx_m} m for {n1} keys"
    );
    let du = f(&a1["px"][0]) - f(&a0["px"][0]);
    assert!(
        (du - n1 * STEP_M * ppm).abs() < 1e-6 && du > 0.0,
        "moved right by {du} px"
    );
    assert!(
        (f(&a1["px"][1]) - f(&a0["px"][1])).abs() < 1e-9,
        "{a0} → {a1}"
    );

    // Held: repeats at 50 Hz.
    hold(&b, Key::Right, 400).await;
    let a2 = settled(&b, f(&a1["t"])).await;
    let n2 = f(&a2["sent"]) - f(&a1["sent"]);
    assert!(
        (8.0..=30.0).contains(&n2),
        "0.4 s held ≈ 20 repeats, got {n2}"
    );
    let dx_m = f(&a2["m"][0]) - f(&a1["m"][0]);
    assert!(
        (dx_m + n2 * STEP_M).abs() < 1e-9,
        "Δx {dx_m} m for {n2} keys"
    );
    assert!(f(&a2["px"][0]) > f(&a1["px"][0]) + 2.0, "{a1} → {a2}");
    b.screenshot("projection-after-right-arrow").await;

    // Left arrow moves it back left.
    hold(&b, Key::Left, 200).await;
    let a3 = settled(&b, f(&a2["t"])).await;
    let n3 = f(&a3["sent"]) - f(&a2["sent"]);
    assert!(
        n3 >= 1.0 && f(&a3["px"][0]) < f(&a2["px"][0]),
        "{a2} → {a3}"
    );

    // Space switches to y; down arrow moves down on screen (base +y: the robot hangs).
    space_to_axis_y(&b).await;
    check_axis_arrow(&b.eval(&probe(true, true)).await, "y");
    let a4 = b.eval(ATTRACTOR).await;
    hold(&b, Key::Down, 200).await;
    let a5 = settled(&b, f(&a4["t"])).await;
    let n5 = f(&a5["sent"]) - f(&a4["sent"]);
    assert!(n5 >= 1.0, "{a4} → {a5}");
    let dy_m = f(&a5["m"][1]) - f(&a4["m"][1]);
    assert!(
        (dy_m - n5 * STEP_M).abs() < 1e-9,
        "Δy {dy_m} m for {n5} keys"
    );
    assert!(f(&a5["px"][1]) > f(&a4["px"][1]), "moved down: {a4} → {a5}");
    assert!(
        (f(&a5["m"][0]) - f(&a4["m"][0])).abs() < 1e-12,
        "x unchanged"
    );
    b.screenshot("projection-after-down-arrow").await;

    // Keyboard mode off: arrows do nothing.
    put_ok(&rig, "/api/keyboard", json!({"enabled": false})).await;
    b.wait_for(
        "keyboard mode off in the page",
        WAIT,
        "return !window.softbciProjection.keyboardActive;",
    )
    .await;
    let a6 = b.eval(ATTRACTOR).await;
    hold(&b, Key::Down, 100).await;
    // Space does not switch the axis either: not in the page, and the server refuses it.
    hold(&b, Key::Space, 0).await;
    let a7 = settled(&b, f(&a6["t"])).await;
    assert_eq!(a7["sent"], a6["sent"], "no keys sent");
    assert_eq!(a7["axis"], "y", "{a7}");
    assert_eq!(a7["m"], a6["m"], "{a6} → {a7}");
    let (s, body) = rest(
        rig.addr,
        "POST",
        "/api/key",
        Some(json!({"key": "switch_axis"})),
    )
    .await;
    assert_eq!(s, 409, "{body}");
    b.assert_no_js_errors("/projection").await;

    b.close().await;
    rig.stop().await;
}

/// The colours at two points near the simulated nozzle of the latest frame's `adl` (or of the
/// default button when there is none): inside its body next to the cap, and just beside it.
const NOZZLE: &str = r#"
const h = window.softbciProjection, c = document.getElementById('view');
const ctx = c.getContext('2d');
const rgb = (p) => Array.from(ctx.getImageData(Math.floor(p[0]), Math.floor(p[1]), 1, 1).data.slice(0, 3));
const side = Math.min(c.width, c.height), ox = (c.width - side) / 2, oy = (c.height - side) / 2;
const ppm = side / (2 * 0.098);
const mine = (p) => [ox + side / 2 - p[0] * ppm, oy + p[1] * ppm]; // mirrored, hanging (default)
const b = h.lastFrame.adl || BUTTON;
const n = [Math.cos(b.push_dir_rad), Math.sin(b.push_dir_rad)], tg = [-n[1], n[0]];
const pt = (a, d) => mine([b.centre_m[0] + a * tg[0] + d * n[0], b.centre_m[1] + a * tg[1] + d * n[1]]);
return { adl: Boolean(h.lastFrame.adl), t: h.lastFrame.t_secs,
         inside: rgb(pt(0.8 * b.cap_half_width_m, 0.001)),
         beside: rgb(pt(b.cap_half_width_m + 0.002, 0.001)) };
"#;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_adl_session_in_simulation_draws_the_nozzle_on_the_projection() {
    let (rig, b) = open_projection("[session]\nautostart = \"none\"\n", [0.05, 0.17]).await;
    // The default button, as the server will report it.
    let button = softbci_core::experiment::adl::ButtonConfig::default();
    let script = NOZZLE.replace(
        "BUTTON",
        &json!({
            "centre_m": button.centre_m, "push_dir_rad": button.push_dir_rad,
            "cap_half_width_m": button.cap_half_width_m,
        })
        .to_string(),
    );
    let grey = [190, 190, 190];
    let orange = [255, 165, 0];
    let before = b.eval(&script).await;
    assert_eq!(before["adl"], false, "{before}");
    assert!(
        !close(&rgb(&before["inside"]), grey, 8),
        "no nozzle outside an ADL session: {before}"
    );
    let (s, body) = rest(
        rig.addr,
        "POST",
        "/api/sessions",
        Some(json!({"kind": "adl_task", "duration_secs": 60})),
    )
    .await;
    assert_eq!(s, 201, "{body}");
    b.wait_for(
        "an ADL frame drawn",
        WAIT,
        "const h = window.softbciProjection; return Boolean(h.lastFrame.adl) && h.framesDrawn > 0;",
    )
    .await;
    // One more frame so the drawn frame is the ADL one.
    let t0 = f(&b.eval(&script).await["t"]);
    newer_frame(&b, t0).await;
    let during = b.eval(&script).await;
    assert_eq!(during["adl"], true, "{during}");
    let inside = rgb(&during["inside"]);
    assert!(
        close(&inside, grey, 8) || close(&inside, orange, 8),
        "the nozzle body is drawn: {during}"
    );
    assert!(
        !close(&rgb(&during["beside"]), grey, 8),
        "nothing drawn beside the cap: {during}"
    );
    b.screenshot("projection-adl").await;
    b.assert_no_js_errors("/projection").await;
    b.close().await;
    rig.stop().await;
}

/// Clicks `button` and waits until the message line `id` says something starting with `prefix`
/// (the line is blanked first, so a message left by an earlier click cannot pass for this one);
/// returns `class|text`.
async fn clicked(b: &Browser, button: &str, id: &str, prefix: &str) -> String {
    b.eval(&format!(
        "document.getElementById({id:?}).textContent = ''; return true;"
    ))
    .await;
    b.click(button).await;
    message(b, id, prefix).await
}

/// Waits until the message line `id` starts with `prefix` and returns `class|text`.
async fn message(b: &Browser, id: &str, prefix: &str) -> String {
    let script = format!(
        "const m = document.getElementById({id:?}); \
         return m.textContent.startsWith({prefix:?}) ? m.className + '|' + m.textContent : null;"
    );
    let v = b
        .wait_for(&format!("#{id} to say {prefix:?}"), WAIT, &script)
        .await;
    v.as_str().unwrap().to_owned()
}

/// The console's stiffness matrix is `expected`.
async fn assert_kp(rig: &Console, expected: Value) {
    let (_, imp) = rest(rig.addr, "GET", "/api/impedance", None).await;
    assert_eq!(imp["kp_n_per_m"], expected, "{imp}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_shows_refusals_next_to_the_control_that_caused_them() {
    let rig =
        Console::start("[sources]\nparticipant = \"label\"\n[session]\nautostart = \"none\"\n")
            .await;
    let b = Browser::start(1400, 1000).await;
    b.goto(&format!("http://{}/dashboard", rig.addr)).await;

    // A wrong token is refused at login.
    b.fill("token", "not-the-operator-token").await;
    clicked(&b, "login-btn", "login-msg", "wrong token").await;
    b.dashboard_login().await;
    b.wait_for(
        "the live stream and the forms filled",
        WAIT,
        "return document.getElementById('conn').textContent === 'live' && document.getElementById('imp-kp').value === '300';",
    )
    .await;

    // 422: a negative stiffness; nothing changes.
    b.fill("imp-kp", "-5").await;
    let m = clicked(&b, "impedance-apply", "impedance-msg", "422 Invalid: ").await;
    assert!(m.starts_with("msg error|"), "{m}");
    assert_kp(&rig, json!([[300.0, 0.0], [0.0, 300.0]])).await;
    // 422: a stiffness matrix that is not positive definite (eigenvalues −100 and 700).
    b.eval("document.querySelector('input[name=imp-mode][value=matrix]').click(); return true;")
        .await;
    b.fill("imp-kp01", "400").await;
    b.fill("imp-kp10", "400").await;
    clicked(&b, "impedance-apply", "impedance-msg", "422 Invalid: ").await;
    assert_kp(&rig, json!([[300.0, 0.0], [0.0, 300.0]])).await;
    // A valid one is applied and said so.
    b.fill("imp-kp01", "20").await;
    b.fill("imp-kp10", "20").await;
    clicked(&b, "impedance-apply", "impedance-msg", "impedance applied").await;
    assert_kp(&rig, json!([[300.0, 20.0], [20.0, 300.0]])).await;

    // 422 from the planner: a 50 mm step is out of range.
    b.fill("pl-step", "50").await;
    clicked(&b, "planner-apply", "planner-msg", "422 Invalid: ").await;

    // 409: nothing to resume from.
    clicked(&b, "resume", "safety-msg", "409 Conflict: ").await;

    // 409: a second session while one runs, naming the running one.
    b.select("session-kind", "free_control").await;
    let started = clicked(&b, "session-start", "session-msg", "started free control: ").await;
    let folder = started.rsplit(": ").next().unwrap().to_owned();
    b.wait_for(
        "the session in the list",
        WAIT,
        &format!("return Boolean(document.querySelector('#sessions tr[data-folder={folder:?}]'));"),
    )
    .await;
    let refused = clicked(&b, "session-start", "session-msg", "409 Conflict: ").await;
    assert!(refused.contains(&folder), "{refused}");
    b.screenshot("dashboard-refusals").await;

    // Esc e-stops from anywhere; the banner says so; resume brings it back.
    b.press(Key::Escape, Duration::ZERO).await;
    b.wait_for(
        "the e-stop banner",
        WAIT,
        "return document.getElementById('mode').textContent === 'E-STOPPED';",
    )
    .await;
    let (_, st) = rest(rig.addr, "GET", "/api/state", None).await;
    assert_eq!(st["mode"]["kind"], "e_stopped", "{}", st["mode"]);
    b.screenshot("dashboard-estopped").await;
    b.click("resume").await;
    b.wait_for(
        "running again",
        WAIT,
        "return document.getElementById('mode').textContent === 'running';",
    )
    .await;

    clicked(
        &b,
        "session-stop",
        "session-msg",
        &format!("stopped {folder}"),
    )
    .await;
    // The row's report link opens the session's report page (fetched here from the page, as
    // the new tab would): the HTML with its figures inline.
    let href = b
        .wait_for(
            "the report link of the stopped session",
            WAIT,
            &format!(
                "const a = document.querySelector('#sessions tr[data-folder={folder:?}].complete a.report-link'); \
                 return a && a.target === '_blank' ? a.href : null;"
            ),
        )
        .await;
    let page = b
        .eval_async(&format!(
            "const done = arguments[arguments.length - 1]; \
             fetch({href}).then(async (r) => {{ \
               const doc = new DOMParser().parseFromString(await r.text(), 'text/html'); \
               done([r.status, r.headers.get('content-type'), \
                 doc.querySelector('[data-status]')?.dataset.status, \
                 doc.querySelectorAll('figure > svg').length, doc.querySelector('h1')?.textContent]); \
             }}, (e) => done(String(e)));"
        ))
        .await;
    assert_eq!(page[0], 200, "{page}");
    assert!(page[1].as_str().unwrap().starts_with("text/html"), "{page}");
    assert_eq!(page[2], "complete", "{page}");
    assert!(page[3].as_u64().unwrap() >= 3, "{page}");
    assert!(page[4].as_str().unwrap().contains(&folder), "{page}");
    // Logged out, the e-stop still stops (it needs no token); resuming needs the token.
    b.click("logout-btn").await;
    clicked(&b, "estop", "safety-msg", "E-stopped").await;
    mode_becomes(&rig, "e_stopped").await;
    clicked(&b, "resume", "safety-msg", "401 Not authorised: ").await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    mode_becomes(&rig, "e_stopped").await;
    b.assert_no_js_errors("/dashboard").await;

    b.close().await;
    rig.stop().await;
}

/// Installed in the cue page before a run: records, at every change of display, what is
/// actually on screen: the symbols whose computed style is visible, and which symbol the page
/// hit-tests at a point inside each one (the topmost element there, in screen pixels).
const CUE_RECORDER: &str = r#"
const cue = window.softbciCue, svg = document.querySelector('svg');
const ids = ['cross', 'arrow-left', 'arrow-right', 'jaw-clench', 'jaw-relax'];
// Stage points (1000×1000 viewBox) inside one symbol each and clear of the others.
const probes = { cross: [500, 440], 'arrow-left': [350, 500], 'arrow-right': [650, 500],
                 'jaw-clench': [450, 475], 'jaw-relax': [450, 415] };
const hit = (id) => {
  const m = svg.getScreenCTM(), [x, y] = probes[id];
  const e = document.elementFromPoint(m.a * x + m.e, m.d * y + m.f);
  return Boolean(e && e.closest('#' + id));
};
window.cueSeen = [];
cue.history.push = function (entry) {
  Array.prototype.push.call(this, entry);
  window.cueSeen.push({ ...entry,
    visible: ids.filter((id) => getComputedStyle(document.getElementById(id)).display !== 'none'),
    hits: ids.filter(hit) });
  return this.length;
};
return true;
"#;

/// A change of the cue display: phase, cued class, server time from the run start (s), and the
/// symbols on screen.
type Shown = (
    Option<&'static str>,
    Option<&'static str>,
    f64,
    Vec<&'static str>,
);

/// What the cue page must show in each phase of a trial cueing `class`.
fn expected_symbols(phase: &str, class: &str) -> Vec<&'static str> {
    let cue = match class {
        "rest" => "arrow-left",
        "imagery" => "arrow-right",
        "clench" => "jaw-clench",
        "relax" => "jaw-relax",
        other => panic!("unknown class {other}"),
    };
    match phase {
        "fixation" | "beep" | "imagery" => vec!["cross"],
        "cue" => vec!["cross", cue],
        _ => vec![],
    }
}

/// Runs one calibration of `kind` with 2 trials per class and checks that the cue page showed,
/// phase by phase, what the server's schedule says, never before the server said it.
async fn cue_run(b: &Browser, rig: &Console, kind: GrazKind, seed: u64) -> usize {
    let name = match kind {
        GrazKind::Imagery => "imagery_calibration",
        GrazKind::Jaw => "jaw_calibration",
    };
    let config = GrazConfig {
        trials_per_class: 2,
        ..GrazConfig::default()
    };
    let schedule = GrazSchedule::new(kind, config, seed).unwrap();
    assert_eq!(b.eval(CUE_RECORDER).await, Value::Bool(true));
    let beeps0 = f(&b.eval("return window.softbciCue.beeps;").await);
    let (s, info) = rest(
        rig.addr,
        "POST",
        "/api/sessions",
        Some(json!({"kind": name, "trials_per_class": 2, "seed": seed})),
    )
    .await;
    assert_eq!(s, 201, "{info}");
    let shot = |phase: &'static str| format!("cue-{name}-{phase}");
    // Screenshots for people, of a phase still on screen after the shot was taken (a check,
    // not a sleep: the first trial whose phase lasts long enough gives it).
    let mut pending: Vec<&str> = vec!["fixation", "cue", "rest"];
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        let now = b
            .eval("const h = window.softbciCue.history; return { n: h.length, phase: window.softbciCue.phase, run: window.softbciCue.run };")
            .await;
        let phase = now["phase"].as_str().map(str::to_owned);
        if let Some(p) = phase.as_deref()
            && let Some(i) = pending.iter().position(|x| *x == p)
        {
            let path = b.screenshot(&shot(pending[i])).await;
            let after = b.eval("return window.softbciCue.history.length;").await;
            if after == now["n"] {
                pending.remove(i);
            } else {
                let _ = std::fs::remove_file(path);
            }
        }
        let seen = f(&b.eval("return window.cueSeen.length;").await) as usize;
        // run_start, five changes per trial, run_end.
        if seen >= 2 + 5 * schedule.trials.len() {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the {name} run did not end on the cue page within 60 s ({seen} changes seen)"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    if !pending.is_empty() {
        eprintln!("no steady screenshot of {pending:?} in the {name} run");
    }
    let seen = b.eval("return window.cueSeen;").await;
    let seen = seen.as_array().unwrap();
    let run = b.eval("return window.softbciCue.run;").await;
    assert_eq!(run["name"], name, "{run}");
    assert_eq!(run["total"], 4, "{run}");
    let t0 = f(&run["started_secs"]);

    // The expected display, change by change, with the server's time of each change.
    let mut expected: Vec<Shown> = vec![(Some("rest"), None, 0.0, vec![])];
    for (i, trial) in schedule.trials.iter().enumerate() {
        let class = trial.class.annotation().trim_start_matches("cue/");
        let m = |p| {
            schedule
                .markers
                .iter()
                .find(|m| m.event == p)
                .unwrap()
                .t_secs
        };
        for (phase, event) in [
            ("fixation", GrazEvent::Fixation { trial: i }),
            ("beep", GrazEvent::Beep { trial: i }),
            (
                "cue",
                GrazEvent::Cue {
                    trial: i,
                    class: trial.class,
                },
            ),
            ("imagery", GrazEvent::CueOff { trial: i }),
            ("rest", GrazEvent::TrialEnd { trial: i }),
        ] {
            let cls = (phase == "cue").then_some(class);
            expected.push((Some(phase), cls, m(event), expected_symbols(phase, class)));
        }
    }
    expected.push((None, None, schedule.duration_secs, vec![]));
    assert_eq!(seen.len(), expected.len(), "{seen:#?}");
    for (got, (phase, cls, at, symbols)) in seen.iter().zip(&expected) {
        assert_eq!(got["phase"].as_str(), *phase, "{got}");
        assert_eq!(got["cls"].as_str(), *cls, "{got}");
        let visible: Vec<&str> = got["visible"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap())
            .collect();
        assert_eq!(&visible, symbols, "visible symbols: {got}");
        assert_eq!(got["hits"], got["visible"], "on screen: {got}");
        // A marker carries the scheduled time exactly; a snapshot can only be later (about one
        // snapshot period, 0.2 s of engine time at ×10; bounded here by the shortest phase,
        // 1 s, so a loaded machine cannot fail it), never show a phase early.
        let late = f(&got["t_secs"]) - (t0 + at);
        match got["via"].as_str().unwrap() {
            "marker" => assert!(late.abs() < 1e-6, "{late} s off schedule: {got}"),
            _ => assert!((-1e-6..0.9).contains(&late), "{late} s off schedule: {got}"),
        }
    }
    // One beep per trial (counted even when the audio device is silent).
    let beeps = f(&b.eval("return window.softbciCue.beeps;").await) - beeps0;
    assert_eq!(beeps as usize, schedule.trials.len());
    // The recording saw the same cues.
    let folder = info["folder"].as_str().unwrap();
    let sessions = b
        .wait_for(
            "the recording closed",
            WAIT,
            &format!(
                "return fetch('/api/sessions/{folder}').then((r) => r.json()).then((s) => s.status === 'complete' ? s : null);"
            ),
        )
        .await;
    let [c1, c2] = CueClass::classes_of(kind);
    for c in [c1, c2] {
        let key = c.annotation().trim_start_matches("cue/");
        assert_eq!(sessions["cues"][key], 2, "{sessions}");
    }
    schedule.trials.len()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_cue_page_shows_fixation_cues_and_rest_as_the_server_schedules_them() {
    // ×10: a 2+2-trial run (≈ 50 s of protocol) takes ≈ 5 s.
    let rig = Console::start(
        "[server]\nclock_speed = 10.0\n[sources]\nparticipant = \"label\"\n\
         [session]\nautostart = \"none\"\n",
    )
    .await;
    let b = Browser::start(1000, 700).await;
    b.goto(&format!("http://{}/cue", rig.addr)).await;
    b.wait_for(
        "the cue page connected and idle",
        WAIT,
        "return Boolean(window.softbciCue) && getComputedStyle(document.getElementById('offline')).display === 'none' && document.getElementById('status').textContent === 'waiting for a calibration run';",
    )
    .await;
    assert_eq!(b.eval("return window.softbciCue.phase;").await, Value::Null);
    // The sound overlay: one click (a user gesture) starts the audio and removes it.
    b.screenshot("cue-sound-overlay").await;
    b.click("sound").await;
    b.wait_for(
        "the sound overlay gone",
        WAIT,
        "return window.softbciCue.soundEnabled && getComputedStyle(document.getElementById('sound')).display === 'none';",
    )
    .await;

    cue_run(&b, &rig, GrazKind::Imagery, 5).await;
    cue_run(&b, &rig, GrazKind::Jaw, 6).await;
    b.assert_no_js_errors("/cue").await;
    // The check sees errors: an uncaught exception and a console.error are reported.
    b.eval("setTimeout(() => { throw new Error('probe-uncaught'); }, 0); console.error('probe-console'); return true;")
        .await;
    let mut errors = Vec::new();
    let deadline = std::time::Instant::now() + WAIT;
    while !(errors.iter().any(|e: &String| e.contains("probe-uncaught"))
        && errors.iter().any(|e| e.contains("probe-console")))
    {
        assert!(
            std::time::Instant::now() < deadline,
            "probe errors not reported: {errors:?}"
        );
        errors.extend(b.js_errors().await);
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    b.close().await;
    rig.stop().await;
}

/// The number in a "81.3 %"-style cell, as a fraction.
fn percent(text: &str) -> f64 {
    let n: f64 = text
        .trim()
        .split(' ')
        .next()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("not a percentage: {text:?}"));
    n / 100.0
}

/// The cells of the report's metrics row `name` for classifier `which`: [OpenViBE, trial-wise].
async fn report_row(b: &Browser, which: &str, name: &str) -> Vec<String> {
    let script = format!(
        "const rows = [...document.querySelectorAll('#report section[data-classifier={which}] table.metrics tr')]; \
         const r = rows.find((r) => r.querySelector('th')?.textContent === {name:?}); \
         return r ? [...r.querySelectorAll('td')].map((d) => d.textContent) : null;"
    );
    let v = b.eval(&script).await;
    v.as_array()
        .unwrap_or_else(|| panic!("no {name:?} row for {which}"))
        .iter()
        .map(|c| c.as_str().unwrap().to_owned())
        .collect()
}

/// The dashboard's newest snapshot: attractor and end effector, m.
async fn live(b: &Browser) -> ([f64; 2], [f64; 2]) {
    let v = b
        .eval("const f = window.softbciDashboard.last; return [f.attractor_m, f.robot.ee_m];")
        .await;
    let p = |v: &Value| [f(&v[0]), f(&v[1])];
    (p(&v[0]), p(&v[1]))
}

/// Runs an imagery calibration from the dashboard's form and waits until the list shows it
/// complete with its cues; returns its folder.
async fn calibrate(b: &Browser, trials_per_class: usize, seed: u64) -> String {
    b.select("session-kind", "imagery_calibration").await;
    b.fill("opt-trials", &trials_per_class.to_string()).await;
    b.fill("opt-seed", &seed.to_string()).await;
    b.fill("opt-note", "P01 browser").await;
    assert_eq!(
        b.eval("return document.getElementById('opt-trials').value;")
            .await,
        json!(trials_per_class.to_string())
    );
    let started = clicked(
        b,
        "session-start",
        "session-msg",
        "started imagery calibration: ",
    )
    .await;
    let folder = started.rsplit(": ").next().unwrap().to_owned();
    let row = format!("#sessions tr[data-folder={folder:?}]");
    let cues = b
        .wait_for(
            "the calibration complete in the list",
            Duration::from_secs(90),
            &format!(
                "const r = document.querySelector({row:?}); \
                 return r && r.classList.contains('complete') ? r.children[6].textContent : null;"
            ),
        )
        .await;
    let n = trials_per_class;
    assert_eq!(
        cues,
        format!("imagery {n}, rest {n}"),
        "cues per class in the list"
    );
    folder
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_experimenter_calibrates_trains_accepts_and_drives_from_the_dashboard() {
    // The signal-level participant at ×50: 6 + 6 trials (≈ 2 min of protocol) take ≈ 3 s.
    let rig = Console::start(
        "[server]\nclock_speed = 50.0\n[sources]\nparticipant = \"signal\"\n\
         [session]\nautostart = \"none\"\ndemo_decoder = false\n",
    )
    .await;
    let b = Browser::start(1400, 1000).await;
    b.goto(&format!("http://{}/dashboard", rig.addr)).await;
    b.dashboard_login().await;
    b.wait_for(
        "the live stream, no decoder yet",
        WAIT,
        "return document.getElementById('conn').textContent === 'live' && document.getElementById('model').textContent === 'No decoder in use.';",
    )
    .await;

    // Bad input first: nothing ticked, then a calibration with too few trials to train on.
    clicked(
        &b,
        "train",
        "train-msg",
        "tick at least one calibration session",
    )
    .await;
    let short = calibrate(&b, 2, 1).await;
    b.click_css(&format!("input[data-folder={short:?}]")).await;
    let refused = clicked(&b, "train", "train-msg", "422 Invalid: too few trials").await;
    assert!(refused.starts_with("msg error|"), "{refused}");
    assert_eq!(
        b.eval("return [document.getElementById('report').childElementCount, document.getElementById('accept').disabled];")
            .await,
        json!([0, true]),
        "no report, nothing to accept"
    );
    b.click_css(&format!("input[data-folder={short:?}]")).await;

    // Imagery calibration, 6 trials per class.
    let calibration = calibrate(&b, 6, 3).await;

    // Tick it, train, and read the report.
    b.click_css(&format!("input[data-folder={calibration:?}]"))
        .await;
    assert_eq!(
        b.text("train-selection").await,
        format!("imagery: {calibration}")
    );
    b.click("train").await;
    let trained = b
        .wait_for(
            "the training report",
            Duration::from_secs(60),
            "const m = document.getElementById('train-msg'); \
             return m.textContent.startsWith('trained ') && document.querySelector('#report .report') ? m.textContent : (m.className.includes('error') ? 'ERROR ' + m.textContent : null);",
        )
        .await;
    let trained = trained.as_str().unwrap();
    assert!(!trained.starts_with("ERROR"), "{trained}");
    let id = trained
        .strip_prefix("trained ")
        .and_then(|s| s.split(':').next())
        .unwrap()
        .to_owned();
    let (s, result) = rest(rig.addr, "GET", &format!("/api/train/{id}"), None).await;
    assert_eq!(s, 200, "{result}");
    let imagery = &result["report"]["imagery"];
    let (ov, tw) = (
        &imagery["openvibe_cv"],
        &imagery["trialwise_cv"]["trial_metrics"],
    );
    // Both cross-validations, side by side, with the server's figures (0.05 %: rounding).
    let near = |cell: &str, x: &Value| (percent(cell) - f(x)).abs() <= 0.0005 + 1e-9;
    let acc = report_row(&b, "imagery", "accuracy").await;
    assert!(near(&acc[0], &ov["mean_accuracy"]), "{acc:?} vs {ov}");
    assert!(near(&acc[1], &tw["accuracy"]), "{acc:?} vs {tw}");
    let bal = report_row(&b, "imagery", "balanced accuracy").await;
    assert!(near(&bal[1], &tw["balanced_accuracy"]), "{bal:?} vs {tw}");
    let kappa = report_row(&b, "imagery", "Cohen's kappa").await;
    assert!(
        (kappa[1].parse::<f64>().unwrap() - f(&tw["kappa"])).abs() <= 0.0005 + 1e-9,
        "{kappa:?}"
    );
    let heads = b
        .eval(
            "return [...document.querySelectorAll('#report section[data-classifier=imagery] table.metrics th')].map((t) => t.textContent).join('|');",
        )
        .await;
    let heads = heads.as_str().unwrap();
    assert!(
        heads.contains("OpenViBE-compatible (") && heads.contains("trial-wise ("),
        "{heads}"
    );
    // The paper's thresholds on the chart, the imagery one marked, and the verdict.
    let marks = b
        .eval(
            "return [...document.querySelectorAll('#report section[data-classifier=imagery] text.threshold-label')].map((t) => t.textContent + (t.classList.contains('active') ? '*' : ''));",
        )
        .await;
    assert_eq!(marks, json!(["75 %*", "85 %"]), "threshold marks");
    let meets = f(&ov["mean_accuracy"]) >= 0.75;
    assert_eq!(result["meets_paper_thresholds"], meets, "{}", ov);
    let verdict = b.text("report-verdict").await;
    assert_eq!(
        verdict,
        if meets {
            "meets the paper's thresholds"
        } else {
            "does not meet the paper's thresholds"
        }
    );
    // ERD/ERS plots and the ICA components, one row each.
    let counts = b
        .eval(
            "return [document.querySelectorAll('#report .plots svg').length, document.querySelectorAll('#report table.ica tr').length - 1];",
        )
        .await;
    assert!(f(&counts[0]) >= 1.0, "ERD/ERS plots: {counts}");
    let components = result["report"]["ica"]["components"].as_array().unwrap();
    assert_eq!(f(&counts[1]) as usize, components.len(), "{counts}");
    b.eval("document.querySelector('#report section[data-classifier=imagery]').scrollIntoView(); return true;")
        .await;
    b.screenshot("dashboard-training-report").await;

    // Accept: the decoder in use is this training. Twelve trials of the simulated participant
    // can land at or under the 95 % chance bound (a loaded machine, an unlucky fold draw): then
    // the page must hold the accept button back until "accept anyway" is ticked.
    let at_chance = result["report"]["imagery"]["at_chance"]
        .as_bool()
        .expect("the report says whether the classifier is at chance");
    let gate = "return [document.getElementById('accept').disabled, document.getElementById('accept-anyway-label').hidden];";
    if at_chance {
        assert_eq!(
            b.eval(gate).await,
            json!([true, false]),
            "held back at chance"
        );
        b.click("accept-anyway").await;
        assert_eq!(
            b.eval("return document.getElementById('accept').disabled;")
                .await,
            json!(false),
            "ticking accept anyway releases the button"
        );
    } else {
        assert_eq!(b.eval(gate).await, json!([false, true]), "above chance");
    }
    clicked(&b, "accept", "train-msg", &format!("model {id} accepted")).await;
    b.wait_for(
        "the decoder shown",
        WAIT,
        &format!(
            "return document.getElementById('model').textContent.startsWith('Decoder in use: {id} (imagery ');"
        ),
    )
    .await;
    let (_, model) = rest(rig.addr, "GET", "/api/model", None).await;
    assert_eq!(model["source"], id.as_str(), "{model}");

    // Free control toward a goal: the attractor and the robot move.
    b.eval("window.scrollTo(0, 0); return true;").await;
    b.select("session-kind", "free_control").await;
    let started = clicked(&b, "session-start", "session-msg", "started free control: ").await;
    let free = started.rsplit(": ").next().unwrap().to_owned();
    let (a0, ee0) = live(&b).await;
    b.fill("goal-x", "-15").await;
    b.fill("goal-y", "150").await;
    clicked(&b, "goal-set", "goal-msg", "goal set").await;
    // The accepted decoder's labels move the attractor, and the robot follows. (Not "to the
    // goal": a decoder from 6 + 6 trials may be poor, and the verdict above says so.)
    b.wait_for(
        "the attractor 2 mm and the robot 1 mm on",
        Duration::from_secs(30),
        &format!(
            "const f = window.softbciDashboard.last; \
             return f.decoding && f.goal_m && Math.hypot(f.attractor_m[0] - {}, f.attractor_m[1] - {}) > 0.002 \
                 && Math.hypot(f.robot.ee_m[0] - {}, f.robot.ee_m[1] - {}) > 0.001;",
            a0[0], a0[1], ee0[0], ee0[1]
        ),
    )
    .await;
    // The live x plot shows the attractor (its green) and the end effector (white).
    let drawn = b
        .eval(
            "const c = document.getElementById('plot-x'), d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; \
             let green = 0, white = 0; \
             for (let i = 0; i < d.length; i += 4) { \
               if (Math.abs(d[i] - 46) < 12 && Math.abs(d[i + 1] - 204) < 12 && Math.abs(d[i + 2] - 113) < 12) green++; \
               if (d[i] > 240 && d[i + 1] > 240 && d[i + 2] > 240) white++; } \
             return [green, white];",
        )
        .await;
    assert!(
        f(&drawn[0]) > 20.0 && f(&drawn[1]) > 20.0,
        "plot pixels: {drawn}"
    );
    b.eval("document.getElementById('live-panel').scrollIntoView(); return true;")
        .await;
    b.screenshot("dashboard-free-control").await;

    // Stop: both recordings listed, complete, nothing overwritten.
    clicked(
        &b,
        "session-stop",
        "session-msg",
        &format!("stopped {free} (complete)"),
    )
    .await;
    let rows = b
        .wait_for(
            "all sessions complete in the list",
            WAIT,
            "const rows = [...document.querySelectorAll('#sessions tr[data-folder]')]; \
             return rows.length === 3 && rows.every((r) => r.classList.contains('complete')) \
               ? rows.map((r) => [r.dataset.folder, r.children[2].textContent]) : null;",
        )
        .await;
    assert_eq!(
        rows,
        json!([
            [free, "free control"],
            [calibration, "imagery calibration"],
            [short, "imagery calibration"]
        ]),
        "newest first"
    );
    for folder in [&free, &calibration, &short] {
        assert!(rig.recordings.join(folder).join("manifest.json").is_file());
    }
    b.eval("window.scrollTo(0, 0); return true;").await;
    b.screenshot("dashboard-sessions").await;
    b.assert_no_js_errors("/dashboard").await;
    b.close().await;
    rig.stop().await;
}

/// Waits (5 s at most) until the published state's mode is `kind` (it is published at the
/// snapshot rate, after the reply that changed it).
async fn mode_becomes(rig: &Console, kind: &str) {
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    loop {
        let (_, st) = rest(rig.addr, "GET", "/api/state", None).await;
        if st["mode"]["kind"] == kind {
            return;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "mode {} instead of {kind}",
            st["mode"]
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Every page carries an e-stop that works without the operator token (the projection and the
/// cue page are open on the participant's screens, the start page anywhere): a click stops the
/// robot, Esc too, and the page says so.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_page_has_an_e_stop_that_works_without_the_token() {
    let rig = Console::start("[sources]\nparticipant = \"none\"\n").await;
    let base = format!("http://{}", rig.addr);
    let b = Browser::start(900, 700).await;
    b.goto(&format!("{base}/")).await;
    // No token in this browser: the pages are as a logged-out operator or the participant has them.
    b.eval("localStorage.clear(); return true;").await;
    for (page, by_key) in [
        ("/projection", false),
        ("/cue", false),
        ("/", false),
        ("/projection", true),
    ] {
        mode_becomes(&rig, "running").await;
        b.goto(&format!("{base}{page}")).await;
        b.wait_for(
            "the e-stop button",
            WAIT,
            "return Boolean(document.getElementById('page-estop'));",
        )
        .await;
        if by_key {
            b.press(Key::Escape, Duration::ZERO).await;
        } else {
            b.click("page-estop").await;
        }
        b.wait_for(
            "the page says it stopped",
            WAIT,
            "return document.getElementById('page-estop-msg').textContent.startsWith('E-stopped');",
        )
        .await;
        mode_becomes(&rig, "e_stopped").await;
        b.assert_no_js_errors(page).await;
        let (s, r) = rest(rig.addr, "POST", "/api/resume", None).await;
        assert_eq!(s, 200, "{r}");
    }
    b.close().await;
    rig.stop().await;
}

/// `POST /api/study/next` asking for the accept step.
async fn ask_for_accept(rig: &Console) -> (u16, Value) {
    rest(
        rig.addr,
        "POST",
        "/api/study/next",
        Some(json!({ "step": "accept" })),
    )
    .await
}

/// The paper's seven steps, short: 6 trials per class, 2 s setpoints, a 10 s ADL task.
const SHORT_PAPER_STUDY: &str = "[study]\nname = \"paper-short\"\n\
    [[study.steps]]\nid = \"calibrate_imagery\"\nkind = \"imagery_calibration\"\ntrials_per_class = 6\nseed = 3\n\
    [[study.steps]]\nid = \"calibrate_jaw\"\nkind = \"jaw_calibration\"\ntrials_per_class = 6\nseed = 4\n\
    [[study.steps]]\nid = \"train\"\nkind = \"train\"\n\
    [[study.steps]]\nid = \"accept\"\nkind = \"accept\"\n\
    [[study.steps]]\nid = \"setpoint_regulation\"\nkind = \"setpoint_regulation\"\nstep_secs = 2.0\n\
    [[study.steps]]\nid = \"privileged_baseline\"\nkind = \"privileged_baseline\"\nstep_secs = 2.0\n\
    [[study.steps]]\nid = \"adl\"\nkind = \"adl_task\"\nduration_secs = 10.0\n";

/// The status the study panel shows for step `id`.
async fn step_status(b: &Browser, id: &str) -> Value {
    b.eval(&format!(
        "const li = document.querySelector('#study-steps li[data-step={id:?}]'); return li ? li.dataset.status : null;"
    ))
    .await
}

/// Waits until the study panel shows step `id` as `status`.
async fn step_becomes(b: &Browser, id: &str, status: &str, limit: Duration) {
    b.wait_for(
        &format!("step {id} {status}"),
        limit,
        &format!(
            "const li = document.querySelector('#study-steps li[data-step={id:?}]'); \
             return li && li.dataset.status === {status:?} ? true : null;"
        ),
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_experimenter_runs_the_papers_seven_step_study_from_the_dashboard() {
    let started = std::time::Instant::now();
    let rig = Console::start(&format!(
        "[server]\nclock_speed = 50.0\n[sources]\nparticipant = \"signal\"\n\
         [session]\nautostart = \"none\"\ndemo_decoder = false\n{SHORT_PAPER_STUDY}"
    ))
    .await;
    let b = Browser::start(1400, 1000).await;
    b.goto(&format!("http://{}/dashboard", rig.addr)).await;
    b.dashboard_login().await;
    b.wait_for(
        "the live stream and the empty study panel",
        WAIT,
        "return document.getElementById('conn').textContent === 'live' \
           && document.getElementById('study-current').textContent.startsWith('No study yet') ? true : null;",
    )
    .await;

    // Not a plain code: the server's refusal, next to the form; no study.
    b.fill("study-participant", "P-01").await;
    let refused = clicked(
        &b,
        "study-start",
        "study-msg",
        "422 Invalid: participant \"P-01\"",
    )
    .await;
    assert!(refused.starts_with("msg error|"), "{refused}");
    let (_, none) = rest(rig.addr, "GET", "/api/study", None).await;
    assert_eq!(none, Value::Null);

    // The configured protocol is shown, editable; an edited protocol out of order is refused
    // with the server's reason, and "Configured protocol" puts the configured one back.
    let ids = "return JSON.parse(document.getElementById('study-protocol').value || '[]').map((s) => s.id).join(',') || null;";
    let listed = b.wait_for("the configured protocol", WAIT, ids).await;
    let seven =
        "calibrate_imagery,calibrate_jaw,train,accept,setpoint_regulation,privileged_baseline,adl";
    assert_eq!(listed, seven);
    b.eval("document.getElementById('study-protocol-box').open = true; return true;")
        .await;
    b.fill("study-participant", "P01").await;
    b.fill("study-protocol", r#"[{"id": "accept", "kind": "accept"}]"#)
        .await;
    let refused = clicked(&b, "study-start", "study-msg", "422 Invalid: step 1").await;
    assert!(
        refused.contains("an accept step needs a train step before it"),
        "{refused}"
    );
    let (_, none) = rest(rig.addr, "GET", "/api/study", None).await;
    assert_eq!(none, Value::Null);
    b.click("study-protocol-reset").await;
    assert_eq!(b.eval(ids).await, seven);
    let ok = clicked(&b, "study-start", "study-msg", "study ").await;
    assert!(ok.ends_with("started for P01"), "{ok}");
    let (_, st) = rest(rig.addr, "GET", "/api/study", None).await;
    assert_eq!(
        st["protocol"], "paper-short",
        "the configured protocol: {st}"
    );
    let steps = [
        ("calibrate_imagery", "imagery_calibration"),
        ("calibrate_jaw", "jaw_calibration"),
        ("train", "train"),
        ("accept", "accept"),
        ("setpoint_regulation", "setpoint_regulation"),
        ("privileged_baseline", "privileged_baseline"),
        ("adl", "adl_task"),
    ];
    let shown = b
        .eval("return [...document.querySelectorAll('#study-steps li')].map((li) => li.dataset.step + ':' + li.dataset.status);")
        .await;
    let mut want: Vec<String> = steps
        .iter()
        .map(|(id, _)| format!("{id}:pending"))
        .collect();
    want[0] = "calibrate_imagery:next".into();
    assert_eq!(shown, json!(want), "seven steps, the first next");

    // A step out of order (another client, or a stale page): 409 with the reason, nothing runs.
    let (s, e) = ask_for_accept(&rig).await;
    assert_eq!(s, 409, "{e}");
    assert!(
        e["error"]
            .as_str()
            .unwrap()
            .contains("the next step is \"calibrate_imagery\""),
        "{e}"
    );
    let (_, state) = rest(rig.addr, "GET", "/api/state", None).await;
    assert!(state["session"].is_null(), "{state}");

    let mut training_id = String::new();
    for (id, kind) in steps {
        assert_eq!(
            b.text("study-next").await,
            format!("Run next step: {id}"),
            "the panel names the next step"
        );
        if kind == "accept" {
            // The training's go/no-go before accept, from its report (shown in the training
            // panel). Six trials per class of the simulated participant can land at chance:
            // then the step is held back until "accept anyway" is ticked.
            let gate = b.text("study-gate").await;
            let (_, t) = rest(rig.addr, "GET", &format!("/api/train/{training_id}"), None).await;
            let at_chance = ["imagery", "jaw"]
                .iter()
                .any(|c| t["report"][c]["at_chance"] == true);
            let held = b
                .eval("return [document.getElementById('study-next').disabled, document.getElementById('study-anyway-label').hidden];")
                .await;
            if at_chance {
                assert!(gate.starts_with("no-go: "), "{gate}");
                assert_eq!(held, json!([true, false]), "held back at chance");
                let (s, e) = ask_for_accept(&rig).await;
                assert_eq!(s, 409, "the server holds it back too: {e}");
                b.click("study-anyway").await;
            } else {
                assert!(gate.starts_with("go: "), "{gate}");
                assert_eq!(held, json!([false, true]), "above chance");
            }
            b.wait_for(
                "the training report in the training panel",
                WAIT,
                &format!(
                    "return window.softbciDashboard.training?.training_id === {training_id:?} \
                       && document.querySelector('#report .report') ? true : null;"
                ),
            )
            .await;
        }
        b.click("study-next").await;
        let limit = if kind.ends_with("_calibration") || kind == "train" {
            Duration::from_secs(120)
        } else {
            Duration::from_secs(60)
        };
        step_becomes(&b, id, "done", limit).await;
        let (_, st) = rest(rig.addr, "GET", "/api/study", None).await;
        let step = st["steps"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["spec"]["id"] == id)
            .unwrap()
            .clone();
        assert_eq!(step["status"], "done", "{st}");
        match kind {
            "train" => {
                training_id = step["training_id"].as_str().unwrap().to_owned();
                assert!(
                    matches!(step["go"].as_str(), Some("go" | "no-go")),
                    "{step}"
                );
            }
            "accept" => {
                assert_eq!(step["training_id"], training_id.as_str());
                b.wait_for(
                    "the accepted decoder shown",
                    WAIT,
                    &format!(
                        "return document.getElementById('model').textContent.startsWith('Decoder in use: {training_id} (') ? true : null;"
                    ),
                )
                .await;
            }
            _ => {
                let folder = step["sessions"][0].as_str().unwrap();
                let m =
                    softbci_server::record::Manifest::read(&rig.recordings.join(folder)).unwrap();
                assert_eq!((m.kind.as_str(), m.status.as_str()), (kind, "complete"));
                assert_eq!(m.participant.as_deref(), Some("P01"));
                assert_eq!(m.study.map(|s| s.step).as_deref(), Some(id));
            }
        }
        // Done steps stay done.
        assert_eq!(step_status(&b, id).await, "done");
    }
    b.wait_for(
        "the study complete",
        WAIT,
        "return document.getElementById('study-current').textContent.endsWith('complete') \
           && document.getElementById('study-next').disabled ? true : null;",
    )
    .await;
    let (_, list) = rest(rig.addr, "GET", "/api/sessions", None).await;
    let mut recorded: Vec<(String, String)> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            assert_eq!(s["participant"], "P01", "{s}");
            (
                s["study_step"].as_str().unwrap().to_owned(),
                s["status"].as_str().unwrap().to_owned(),
            )
        })
        .collect();
    recorded.sort();
    assert_eq!(
        recorded,
        [
            "adl",
            "calibrate_imagery",
            "calibrate_jaw",
            "privileged_baseline",
            "setpoint_regulation"
        ]
        .map(|s| (s.to_owned(), "complete".to_owned())),
        "five sessions, one per session step"
    );
    b.eval("document.getElementById('study-panel').scrollIntoView(); return true;")
        .await;
    b.screenshot("dashboard-study").await;
    b.assert_no_js_errors("/dashboard").await;
    b.close().await;
    rig.stop().await;
    eprintln!(
        "seven-step study in the browser: {:.1} s wall time",
        started.elapsed().as_secs_f64()
    );
}
