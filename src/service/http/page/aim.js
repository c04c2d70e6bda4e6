/*
 * lightprobe operator page: the Aim tab.
 *
 * A classic script: it shares the global scope with the page's other
 * scripts, loaded in order by index.html (the list: common.js).
 */
"use strict";

/* =====================================================================
 * Aim: the live preview with the ball's circle, focus and clipping.
 * Polled every ~300 ms, only while the tab is shown and the page visible
 * (the daemon runs its preview only while someone asks).
 * ===================================================================== */

const aim = {
  timer: null,
  inFlight: false,
  shownSeq: 0, // the seq of the picture in <img>
  loadingSeq: 0, // the seq being loaded (0: none)
  pending: null, // the aim that belongs to the picture being loaded
  focusMax: 0, // the sharpest focus seen on this page
};

const AIM_PERIOD_MS = 300;

const aimActive = () => currentTab === "aim" && !document.hidden && session.ready && !session.loggedOut;

/** Starts polling the aim (when it is not already running). */
function aimStart() {
  if (aim.timer === null && !aim.inFlight && aimActive()) aimTick();
}

function aimStop() {
  clearTimeout(aim.timer);
  aim.timer = null;
}

async function aimTick() {
  aim.timer = null;
  if (!aimActive()) return;
  aim.inFlight = true;
  const r = await apiGet("/api/aim");
  aim.inFlight = false;
  if (r.ok && r.aim) {
    showMessage($("aim-error"), "");
    renderAim(r.aim);
  } else if (!session.loggedOut) {
    showMessage($("aim-error"), `No preview: ${r.error}`);
  }
  if (aimActive() && aim.timer === null) aim.timer = setTimeout(aimTick, r.ok ? AIM_PERIOD_MS : 2000);
}

/** What each aim source means, for the operator. */
const AIM_SOURCES = {
  live: ["live", "The camera is streaming: this is now."],
  "last shot": ["last shot", "A DSLR: every preview fires the shutter, so this is the newest frame it took."],
  paused: ["paused while capturing", "A bracket has the camera: this is the last picture before it."],
  starting: ["starting", "No picture yet: the preview is starting."],
};

/** Draws one aim answer: the texts now, the circle with its picture. */
function renderAim(a) {
  // Where the picture comes from.
  const [word, note] = AIM_SOURCES[a.source] || [String(a.source || "unknown"), ""];
  const source = $("aim-source");
  source.textContent = word;
  source.dataset.source = a.source || "unknown";
  const age = num(a.age_s);
  const stale = age !== null && age > 3 && a.source === "live" ? ` The picture is ${age.toFixed(0)} s old.` : "";
  $("aim-source-note").textContent = note + stale;
  $("aim-exposure").textContent = num(a.exposure_s) ? `Preview exposure ${fmtExposure(a.exposure_s)}` : "";

  // The ball: its radius, or why there is none.
  const c = Array.isArray(a.circle) && a.circle.length === 3 ? a.circle : null;
  if (c) {
    $("aim-radius").textContent = `r = ${c[2].toFixed(1)} px`;
    const share = num(a.height) ? ` (the ball is ${((200 * c[2]) / a.height).toFixed(0)} % of the frame's height)` : "";
    $("aim-ball-note").textContent = `centre at ${c[0].toFixed(0)}, ${c[1].toFixed(0)} px${share}`;
  } else {
    $("aim-radius").textContent = `no ball: ${a.circle_error || "not found"}`;
    $("aim-ball-note").textContent = "Point the camera at the chrome ball.";
  }

  renderFocus(num(a.focus));
  renderClips(a);
  renderAimWarnings(a);

  // The picture: ask for a new JPEG only once seq ≥ 1 and when it changed,
  // one at a time (a JPEG asked for too early would 404, a console error).
  // A "starting" aim of no size has no picture even with a seq (the camera
  // failed before its first frame). The circle is drawn when its picture
  // has loaded, so the two match; with the same picture it is drawn at once.
  const seq = num(a.seq) || 0;
  const hasPicture = seq >= 1 && a.source !== "starting" && num(a.width) > 0;
  if (hasPicture && seq !== aim.shownSeq) {
    if (!aim.loadingSeq) loadAimPicture(a);
  } else if (!aim.loadingSeq) {
    drawAimOverlay(a);
  }
  if (seq < 1) {
    // No picture (yet, or again after a restart of the daemon).
    $("aim-placeholder").hidden = false;
    $("aim-img").hidden = true;
  }
}

/** Loads the picture of aim `a`; its overlay follows when it is shown. */
function loadAimPicture(a) {
  const img = $("aim-img");
  aim.loadingSeq = a.seq;
  aim.pending = a;
  img.src = `/api/aim.jpg?seq=${encodeURIComponent(a.seq)}`;
}

function onAimPictureLoaded() {
  const a = aim.pending;
  aim.shownSeq = aim.loadingSeq;
  aim.loadingSeq = 0;
  aim.pending = null;
  $("aim-img").hidden = false;
  $("aim-placeholder").hidden = true;
  if (a) drawAimOverlay(a);
}

function onAimPictureFailed() {
  const a = aim.pending;
  aim.shownSeq = aim.loadingSeq; // do not ask for the same picture again
  aim.loadingSeq = 0;
  aim.pending = null;
  if (a) drawAimOverlay(a);
  if (!session.loggedOut) showMessage($("aim-error"), "The preview picture could not be loaded; trying the next one.");
}

/**
 * The overlay: its viewBox is the full frame (width × height px) and the
 * frame box takes the frame's aspect ratio, so the circle's cx, cy, r are
 * the daemon's full-frame pixels, drawn wherever the picture is shown (a
 * scaled-down JPEG fills the same box).
 */
function drawAimOverlay(a) {
  const w = num(a.width);
  const h = num(a.height);
  const svg = $("aim-overlay");
  if (w && h) {
    svg.setAttribute("viewBox", `0 0 ${w} ${h}`);
    $("aim-frame").style.aspectRatio = `${w} / ${h}`;
    const gh = $("aim-guide-h");
    const gv = $("aim-guide-v");
    gh.setAttribute("x2", w);
    gh.setAttribute("y1", h / 2);
    gh.setAttribute("y2", h / 2);
    gv.setAttribute("x1", w / 2);
    gv.setAttribute("x2", w / 2);
    gv.setAttribute("y2", h);
  }
  const circle = $("aim-circle");
  const centre = $("aim-centre");
  const c = Array.isArray(a.circle) && a.circle.length === 3 ? a.circle : null;
  if (c) {
    circle.setAttribute("cx", c[0]);
    circle.setAttribute("cy", c[1]);
    circle.setAttribute("r", c[2]);
    circle.setAttribute("display", "inline");
    centre.setAttribute("cx", c[0]);
    centre.setAttribute("cy", c[1]);
    centre.setAttribute("r", Math.max(3, (w || 1000) / 250));
    centre.setAttribute("display", "inline");
  } else {
    circle.setAttribute("display", "none");
    centre.setAttribute("display", "none");
  }
}

/** Focus: a bar against the sharpest seen on this page, and the number. */
function renderFocus(focus) {
  const box = $("aim-focus");
  const bar = box.querySelector(".bar");
  const fill = box.querySelector(".fill");
  const value = box.querySelector(".value");
  if (focus === null) {
    fill.style.width = "0%";
    bar.setAttribute("aria-valuenow", "0");
    value.textContent = "— (no ball)";
    return;
  }
  aim.focusMax = Math.max(aim.focusMax, focus);
  const share = aim.focusMax > 0 ? (100 * focus) / aim.focusMax : 0;
  fill.style.width = `${share.toFixed(1)}%`;
  bar.setAttribute("aria-valuenow", share.toFixed(0));
  value.textContent = `${Number(focus.toPrecision(3))} (${share.toFixed(0)} % of best)`;
}

/** The ball's clip at the plan's shortest and longest stops. */
function renderClips(a) {
  const line = (clip, which) =>
    clip && typeof clip === "object"
      ? `${clip.label || fmtExposure(clip.exposure_s)}: ${fmtPct(clip.clipped)} of the ball clipped`
      : `${which} stop: not measured yet`;
  const short = $("aim-clip-short");
  short.textContent = line(a.shortest, "shortest");
  short.dataset.clipped = a.shortest && num(a.shortest.clipped) > 0 ? "true" : "false";
  $("aim-clip-long").textContent = line(a.longest, "longest");
}

/**
 * The daemon's warnings, and ours: a clip at the shortest stop means the
 * brightest light (the sun, a lamp) will be lost: it is shown first and
 * prominent, suggesting the ND filter. A daemon warning about it (it names
 * the ND filter or the shortest stop) is made prominent instead of repeated.
 */
function renderAimWarnings(a) {
  const list = $("aim-warnings");
  const warnings = Array.isArray(a.warnings) ? a.warnings.map(String) : [];
  const clipsShort = a.shortest && num(a.shortest.clipped) > 0;
  const isNdWarning = (w) => /\bND\b|shortest/i.test(w);
  const items = [];
  if (clipsShort && !warnings.some(isNdWarning)) {
    items.push(
      el("li", { class: "prominent" },
        `The ball clips even at the shortest stop (${a.shortest.label || fmtExposure(a.shortest.exposure_s)}): ` +
        "fit an ND filter before capturing, or the brightest light will be lost.")
    );
  }
  for (const w of warnings) {
    items.push(el("li", clipsShort && isNdWarning(w) ? { class: "prominent" } : null, w));
  }
  // Prominent ones first.
  items.sort((x, y) => (y.classList.contains("prominent") ? 1 : 0) - (x.classList.contains("prominent") ? 1 : 0));
  // Replaced only when they change (the list is a live region: a screen
  // reader reads it out when it changes, not at every poll).
  const key = items.map((li) => `${li.className}|${li.textContent}`).join("\n");
  if (list.dataset.key === key) return;
  list.dataset.key = key;
  list.replaceChildren(...items);
}

function setUpAim() {
  const img = $("aim-img");
  img.addEventListener("load", onAimPictureLoaded);
  img.addEventListener("error", onAimPictureFailed);
  $("aim-focus-reset").addEventListener("click", () => {
    aim.focusMax = 0; // the next picture sets a new best
    $("aim-focus").querySelector(".fill").style.width = "0%";
    $("aim-focus").querySelector(".value").textContent = "—";
  });
  // Stop asking while the tablet's screen is off or the page is in the background.
  document.addEventListener("visibilitychange", () => {
    if (aimActive()) aimStart();
    else aimStop();
  });
}
