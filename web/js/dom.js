// Tiny DOM helpers: the pages build their tables and plots with these instead of a framework.

/**
 * Creates an element. `attrs` keys starting with "on" become listeners, `class`/`text`/`html`
 * are shortcuts, everything else is an attribute; children may be strings, nodes or arrays.
 * @param {string} tag
 * @param {Object} [attrs]
 * @param {...any} children
 * @returns {HTMLElement}
 */
export function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (k === "class") e.className = v;
    else if (k === "text") e.textContent = v;
    else e.setAttribute(k, v === true ? "" : v);
  }
  append(e, children);
  return e;
}

/** The SVG flavour of `el` (SVG elements need their namespace). */
export function svg(tag, attrs = {}, ...children) {
  const e = document.createElementNS("http://www.w3.org/2000/svg", tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null) continue;
    if (k === "text") e.textContent = v;
    else e.setAttribute(k, String(v));
  }
  append(e, children);
  return e;
}

function append(parent, children) {
  for (const c of children.flat(Infinity)) {
    if (c === null || c === undefined || c === false) continue;
    parent.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
}

/** `document.getElementById`, failing loudly (a missing id is a bug in the page). */
export function byId(id) {
  const e = document.getElementById(id);
  if (!e) throw new Error(`no element #${id}`);
  return e;
}

/** Formats a number with `digits` decimals, or "–" for null/undefined/non-finite. */
export function fmt(x, digits = 2) {
  return typeof x === "number" && Number.isFinite(x) ? x.toFixed(digits) : "–";
}

/** Formats a fraction as a percentage, or "–". */
export function pct(x, digits = 1) {
  return typeof x === "number" && Number.isFinite(x) ? `${(100 * x).toFixed(digits)} %` : "–";
}
