//! The projection view: the scene as the original drew it, for every mirror and base setting,
//! the keyboard baseline moving the attractor on screen, and the ADL nozzle in simulation.

use fantoccini::key::Key;
use serde_json::{Value, json};
use softbci_e2e::browser::{Browser, rest};
use softbci_e2e::{Console, TOKEN};

use super::{WAIT, f, hold};

/// The default planner step, m (0.2 mm).
const STEP_M: f64 = 0.0002;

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
