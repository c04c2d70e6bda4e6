/*
 * lightprobe operator page.
 *
 * Plain ES2020, no framework, no build step, no modules. The page talks to
 * the daemon through:
 *   - GET  /api/status   every 2 s (header state, Status tab, job recovery)
 *   - GET  /api/aim      every ~300 ms while the Aim tab is shown
 *   - GET  /api/list     and POST /api {"cmd":"get"} for the Check tab
 *   - POST /api          capture, cancel, confirm, calibrate, delete
 *   - EventSource /api/events for job state, progress, new captures
 * Every request sends the login cookie (credentials: "same-origin"). A 401
 * stops the polling and shows a "Log in" link, and a browser that has never
 * logged in is shown the link without asking (see loginEvidence: a refused
 * request is a console error); other failures are shown in the page, never
 * thrown, so the console stays clean.
 *
 * The parts are classic scripts, not modules: they share the global
 * scope, and index.html loads them in this order (`defer`). Each only
 * declares its part; main.js, last, starts the page.
 *   common.js     helpers and formatting; the API layer (call(), login
 *                 state); header and banners
 *   events.js     status polling; the event stream
 *   status.js     the Status tab
 *   aim.js        the Aim tab
 *   capture.js    the Capture tab (and job recovery from status)
 *   check.js      the Check tab
 *   calibrate.js  the Calibrate tab
 *   main.js       tabs; start-up
 */
"use strict";

/* =====================================================================
 * Helpers
 * ===================================================================== */

/** The element with this id. */
const $ = (id) => document.getElementById(id);

/**
 * Makes an element: `el("p", {class: "note"}, "text", child)`. Attributes
 * are set with setAttribute (booleans: present when true); children may be
 * strings (added as text, never parsed as HTML: labels and errors come from
 * the operator and the daemon) or nodes; null and false are skipped.
 */
function el(tag, attrs, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === false || value === null || value === undefined) continue;
    node.setAttribute(key, value === true ? "" : String(value));
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined || child === false) continue;
    node.append(typeof child === "string" || typeof child === "number" ? String(child) : child);
  }
  return node;
}

/** Shows a message in an element (hidden when there is none). */
function showMessage(node, text) {
  node.textContent = text || "";
  node.hidden = !text;
}

/** Replaces a <dl>'s content with [term, value, class?] rows. */
function fillList(dl, rows) {
  dl.replaceChildren();
  for (const [term, value, cls] of rows) {
    dl.append(el("dt", null, term), el("dd", cls ? { class: cls } : null, value));
  }
}

/** A number, or null when it is not a finite number. */
const num = (x) => (typeof x === "number" && Number.isFinite(x) ? x : null);

/** A fraction (0..1) as a percentage: 0.0002 → "0.02 %", 2.7e-5 → "0.0027 %". */
function fmtPct(fraction) {
  const f = num(fraction);
  if (f === null) return "—";
  const p = f * 100;
  if (p === 0) return "0 %";
  if (p < 0.01) return `${Number(p.toPrecision(2))} %`;
  if (p < 1) return `${p.toFixed(2)} %`;
  if (p < 10) return `${p.toFixed(1)} %`;
  return `${p.toFixed(0)} %`;
}

/** An exposure in words: 0.005 → "1/200 s", 0.2047 → "0.205 s", 2 → "2 s". */
function fmtExposure(seconds) {
  const s = num(seconds);
  if (s === null || s <= 0) return "—";
  if (s >= 1) return `${Number(s.toPrecision(3))} s`;
  const inverse = 1 / s;
  const whole = Math.round(inverse);
  if (whole >= 2 && Math.abs(inverse - whole) / whole < 0.015) return `1/${whole} s`;
  return `${Number(s.toPrecision(3))} s`;
}

/** Seconds as a plain decimal, up to 4 significant digits: "0.0001 s". */
function fmtSeconds(seconds) {
  const s = num(seconds);
  return s === null ? "—" : `${Number(s.toPrecision(4))} s`;
}

/** A serde Duration ({secs, nanos}) or a number, in seconds (null if neither). */
function durationSecs(d) {
  if (num(d) !== null) return d;
  if (d && num(d.secs) !== null) return d.secs + (num(d.nanos) || 0) * 1e-9;
  return null;
}

/** Bytes in decimal units, as the daemon's `ctl status` prints them. */
function fmtBytes(n) {
  const b = num(n);
  if (b === null) return "—";
  if (b >= 1e12) return `${(b / 1e12).toFixed(1)} TB`;
  if (b >= 1e9) return `${(b / 1e9).toFixed(1)} GB`;
  if (b >= 1e6) return `${(b / 1e6).toFixed(1)} MB`;
  return `${(b / 1e3).toFixed(0)} kB`;
}

/** An uptime: "12 s", "4 min 10 s", "2 h 03 min". */
function fmtUptime(seconds) {
  const s = Math.max(0, Math.floor(num(seconds) || 0));
  const h = Math.floor(s / 3600);
  const m = Math.floor((s % 3600) / 60);
  const sec = s % 60;
  if (h > 0) return `${h} h ${String(m).padStart(2, "0")} min`;
  if (m > 0) return `${m} min ${String(sec).padStart(2, "0")} s`;
  return `${sec} s`;
}

/** An ISO 8601 UTC time in the tablet's local time, with the UTC time after it. */
function fmtTime(iso) {
  if (!iso) return "—";
  const t = new Date(iso);
  if (Number.isNaN(t.getTime())) return String(iso);
  const local = t.toLocaleString(undefined, { dateStyle: "medium", timeStyle: "short" });
  return `${local} (${t.toISOString().slice(11, 16)} UTC)`;
}

/** "1 view", "3 views". */
const plural = (n, one, many) => `${n} ${n === 1 ? one : many}`;

/** A colour variable of the stylesheet (for drawing canvases). */
const cssColor = (name) => getComputedStyle(document.documentElement).getPropertyValue(name).trim() || "#888";

/**
 * Sizes a canvas's bitmap to its displayed size times the pixel ratio and
 * returns its 2D context scaled to CSS pixels, with the CSS size.
 */
function prepareCanvas(canvas) {
  const ratio = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(canvas.clientWidth || 300));
  const h = Math.max(1, Math.round(canvas.clientHeight || 150));
  if (canvas.width !== Math.round(w * ratio) || canvas.height !== Math.round(h * ratio)) {
    canvas.width = Math.round(w * ratio);
    canvas.height = Math.round(h * ratio);
  }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
  ctx.clearRect(0, 0, w, h);
  return { ctx, w, h };
}

/* =====================================================================
 * The API layer: every request goes through call(), which never throws.
 * It answers the daemon's JSON, or {ok: false, error} for any failure.
 * ===================================================================== */

const session = {
  ready: false, // status has answered once: the login is good, the tabs may poll
  loggedOut: false, // a 401 came: polling stops until the operator logs in
  offline: false, // the last request could not reach the daemon
};

/** Fetches `url`; the reply's JSON, or {ok: false, error: "…"}. */
async function call(url, init) {
  if (session.loggedOut) return { ok: false, error: "not logged in" };
  let response;
  try {
    response = await fetch(url, { credentials: "same-origin", cache: "no-store", ...init });
  } catch (e) {
    setOffline(true);
    return { ok: false, offline: true, error: `cannot reach the daemon (${e && e.message ? e.message : e})` };
  }
  setOffline(false);
  if (response.status === 401) {
    needLogin();
    return { ok: false, error: "not logged in: use the Log in link at the top" };
  }
  let text = "";
  try {
    text = await response.text();
  } catch (e) {
    return { ok: false, error: `the daemon's answer was cut off (${e && e.message ? e.message : e})` };
  }
  let body = null;
  try {
    body = JSON.parse(text);
  } catch (e) {
    body = null; // a plain-text answer (503 busy, 429 slow down): shown as is
  }
  if (!body || typeof body !== "object" || Array.isArray(body)) {
    return { ok: false, error: text.trim() || `HTTP ${response.status} ${response.statusText}` };
  }
  if (!response.ok && body.ok !== false) {
    return { ok: false, error: body.error || `HTTP ${response.status} ${response.statusText}` };
  }
  if (body.ok === false && !body.error) body.error = `HTTP ${response.status}`;
  return body;
}

/** GET a JSON path. */
const apiGet = (path) => call(path);

/** POST one request to /api. */
const apiPost = (request) =>
  call("/api", {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify(request),
  });

/** The daemon said 401: stop asking, and show the Log in link. */
function needLogin() {
  if (session.loggedOut) return;
  loginEvidence.forget();
  showLoggedOut("The daemon did not accept this browser's login (it may have restarted with a new token).");
}

/** Shows the Log in link with `why`, and stops every request. */
function showLoggedOut(why) {
  session.loggedOut = true;
  $("login-why").textContent = why;
  $("login-box").hidden = false;
  setDaemonState("login", "not logged in");
  $("aim-placeholder").textContent = "Log in to see the camera's preview.";
  stopEvents();
  aimStop();
  clearTimeout(statusPoll.timer);
}

/** "Try again" after logging in elsewhere: ask the daemon once more. */
function retryLogin() {
  session.loggedOut = false;
  $("login-box").hidden = true;
  setDaemonState("unknown", "connecting…");
  pollStatus();
}

/**
 * Whether this browser has logged in, as far as the page can tell without
 * asking. The login cookie is HttpOnly (invisible here), and any request
 * the daemon refuses with 401 is logged as an error in the browser's
 * console, so a page that has never seen a login does not ask: it shows
 * the Log in link. Evidence of a login: the daemon's login form just sent
 * the browser here (the referrer), or an earlier answer on this origin
 * (a flag in localStorage, dropped again on a 401).
 */
const loginEvidence = {
  KEY: "lightprobe.logged-in",
  present() {
    try {
      const from = document.referrer ? new URL(document.referrer) : null;
      if (from && from.origin === location.origin && from.pathname === "/login") return true;
      return window.localStorage.getItem(this.KEY) === "1";
    } catch (e) {
      return true; // no storage to tell: ask the daemon
    }
  },
  remember() {
    try {
      window.localStorage.setItem(this.KEY, "1");
    } catch (e) {
      /* no storage: the referrer still tells after each login */
    }
  },
  forget() {
    try {
      window.localStorage.removeItem(this.KEY);
    } catch (e) {
      /* no storage */
    }
  },
};

/* =====================================================================
 * Header and banners
 * ===================================================================== */

/** The header's state badge: idle / capturing / processing (or trouble). */
function setDaemonState(state, words) {
  const badge = $("daemon-state");
  badge.dataset.state = state;
  badge.textContent = words || state;
}

/** Whether the last request reached the daemon; shown as a banner. */
function setOffline(offline) {
  if (session.offline === offline) return;
  session.offline = offline;
  if (offline) {
    setDaemonState("offline", "no connection");
    banner.set("connection", "Cannot reach the daemon: is it running, and is this tablet on the rig's network? Retrying…");
  } else {
    banner.set("connection", null);
    if (statusPoll.last) setDaemonState(statusPoll.last.state);
  }
}

/** The banner under the header: one line per topic (connection, camera, daemon). */
const banner = {
  topics: new Map(),
  set(topic, text) {
    if (text) this.topics.set(topic, text);
    else this.topics.delete(topic);
    const node = $("banner");
    node.replaceChildren(...[...this.topics.values()].map((t) => el("span", null, t)));
    node.hidden = this.topics.size === 0;
  },
};
