/*
 * lightprobe operator page: the Capture tab, and the recovery of job
 * state from status.
 *
 * A classic script: it shares the global scope with the page's other
 * scripts, loaded in order by index.html (the list: common.js).
 */
"use strict";

/* =====================================================================
 * Capture: start a bracket, follow it stop by stop, answer the ND prompt.
 * ===================================================================== */

const FINAL = new Set(["done", "failed", "cancelled"]);

/** The capture job this page follows. */
const cap = {
  job: null, // its id ("job-3")
  status: null, // its latest job status
  knownAt: 0, // performance.now() when it became known (for status recovery)
  missing: 0, // status polls in a row that did not list it
  stops: 0, // stops in its bracket
  ndChangedAt: 0, // performance.now() when the ND prompt last changed
};

/** Jobs known to be calibrations (their events belong to the Calibrate tab). */
const calibJobs = new Set();

const capActive = () => cap.job !== null && !FINAL.has(cap.status);

/** One custom stop: "1/200", "0.5", "2" (seconds). */
const STOP_RE = /^(\d+\/\d+|\d+(\.\d+)?|\.\d+)$/;

/** A stop's length in seconds ("1/200" → 0.005). */
function stopSeconds(stop) {
  const [a, b] = stop.split("/").map(Number);
  return b === undefined ? a : a / b;
}

/** Reads the capture form into a request, or throws an Error saying what to fix. */
function captureRequest() {
  const request = { cmd: "capture" };
  const mode = $("capture-mode").value;
  if (mode === "custom") {
    const stops = $("capture-stops").value.split(",").map((s) => s.replace(/\s+/g, "")).filter(Boolean);
    if (stops.length === 0) throw new Error("Give at least one stop, e.g. 1/200, 1/30, 1/2.");
    const bad = stops.find((s) => !STOP_RE.test(s) || !(stopSeconds(s) > 0 && Number.isFinite(stopSeconds(s))));
    if (bad) throw new Error(`"${bad}" is not a stop: write seconds like 1/200, 0.5 or 2.`);
    request.stops = stops;
  } else if (mode === "auto") {
    request.auto = true;
  }
  const label = $("capture-label").value.trim();
  if (label) {
    if (label.length > 200) throw new Error("The label is longer than 200 characters.");
    request.label = label;
  }
  const xyz = ["capture-x", "capture-y", "capture-z"].map((id) => $(id));
  const given = xyz.filter((input) => input.value.trim() !== "" || input.validity.badInput);
  if (given.length > 0) {
    if (given.length < 3) throw new Error("Give the probe's position as all three of x, y, z (m), or none.");
    const values = xyz.map((input) => Number(input.value));
    if (values.some((v) => !Number.isFinite(v)) || xyz.some((input) => input.validity.badInput)) {
      throw new Error("The probe's position must be three numbers, in metres.");
    }
    request.position_m = values;
  }
  return request;
}

async function startCapture(e) {
  e.preventDefault();
  const error = $("capture-error");
  let request;
  try {
    request = captureRequest();
  } catch (err) {
    showMessage(error, err.message);
    return;
  }
  showMessage(error, "");
  const button = $("capture-start");
  button.disabled = true; // no double start from a double tap
  const r = await apiPost(request);
  button.disabled = false;
  if (!r.ok) {
    showMessage(error, `The capture was not started: ${r.error}`);
    return;
  }
  // Its first events may have come before this answer (and a stop's
  // progress may already have made the page follow it).
  if (cap.job !== r.job) {
    followCapture(r.job);
    setJobState("queued", r.ahead > 0 ? `queued, ${plural(r.ahead, "job", "jobs")} ahead` : "queued");
    for (const ev of recentEventsOf(r.job)) {
      if (ev.event === "job") captureJobEvent(ev);
      else if (num(ev.stop) !== null) captureProgress(ev);
    }
  }
  pollStatusSoon();
}

/** Follows capture job `id` from now on: a fresh list of stops. */
function followCapture(id) {
  cap.job = id;
  cap.status = "queued";
  cap.knownAt = performance.now();
  cap.missing = 0;
  cap.stops = 0;
  calibJobs.delete(id);
  $("progress").replaceChildren();
  showNdPrompt(null);
  updateCaptureButtons();
}

/** The job line: "job-3: capturing" (and a link to Check when done). */
function setJobState(status, words, captureId) {
  cap.status = status;
  const line = $("job-state");
  line.dataset.status = status;
  line.replaceChildren(el("strong", null, cap.job || "job"), `: ${words}`);
  if (status === "done" && captureId) {
    const link = el("a", { href: "#check" }, "Check it");
    link.addEventListener("click", (ev) => {
      ev.preventDefault();
      showTab("check");
    });
    line.append(link);
  }
  updateCaptureButtons();
}

function updateCaptureButtons() {
  const s = statusPoll.last;
  $("capture-cancel").disabled = !(capActive() || (s && (s.running || (s.queued || []).length)));
}

/** A job event for the followed capture. */
function captureJobEvent(ev) {
  const words = {
    queued: "queued",
    started: "capturing",
    waiting: `waiting${ev.reason ? `: ${ev.reason}` : ""}`,
    retrying: `retrying${ev.reason ? `: ${ev.reason}` : ""}`,
    processing: `processing${ev.capture ? ` ${ev.capture}` : ""} (HDR, illumination, preview)`,
    done: `done: ${ev.capture || "the capture"} is ready`,
    failed: `failed: ${ev.error || "no reason given"}`,
    cancelled: `cancelled${ev.error ? `: ${ev.error}` : ""}`,
  }[ev.status] || String(ev.status);
  setJobState(ev.status, words, ev.capture);
  if (ev.status === "retrying") {
    // The job runs again from its first stop: a fresh list of stops.
    $("progress").replaceChildren();
    cap.stops = 0;
  }
  showNdPrompt(ev.status === "waiting" && num(ev.nd_od) !== null ? { od: ev.nd_od, reason: ev.reason } : null);
  if (FINAL.has(ev.status)) {
    for (const row of $("progress").querySelectorAll(".stop.active")) row.classList.remove("active");
  }
}

/**
 * The ND prompt: fit (or take off) the filter, then Done sends confirm.
 * `changedAt` notes when it last changed, so that a status answer asked
 * before then does not undo it.
 */
function showNdPrompt(nd) {
  cap.ndChangedAt = performance.now();
  const box = $("nd-prompt");
  if (!nd) {
    box.hidden = true;
    return;
  }
  const od = Number(nd.od);
  box.querySelector(".nd-text").textContent =
    od > 0 ? `Fit ND ${od.toFixed(1)} — then press Done` : "Take the ND filter off — then press Done";
  box.querySelector(".nd-reason").textContent = nd.reason || "";
  showMessage(box.querySelector(".nd-error"), "");
  $("nd-done").disabled = false;
  box.hidden = false;
}

async function confirmNd() {
  if (!cap.job) return;
  const button = $("nd-done");
  button.disabled = true;
  const r = await apiPost({ cmd: "confirm", id: cap.job });
  button.disabled = false;
  if (r.ok) {
    showNdPrompt(null);
    setJobState("started", "capturing (filter confirmed)");
  } else {
    showMessage($("nd-prompt").querySelector(".nd-error"), `Not confirmed: ${r.error}`);
  }
}

async function cancelCapture() {
  const request = capActive() ? { cmd: "cancel", id: cap.job } : { cmd: "cancel" };
  const r = await apiPost(request);
  showMessage($("capture-error"), r.ok ? "" : `Not cancelled: ${r.error}`);
  pollStatusSoon();
}

/** The row of stop `n`, made (with any rows before it) when first needed. */
function stopRow(n) {
  const list = $("progress");
  let row = list.querySelector(`.stop[data-stop="${n}"]`);
  if (row) return row;
  for (let i = list.children.length; i <= n; i += 1) {
    list.append(
      el("div", { class: "stop", "data-stop": i },
        el("div", { class: "stop-head" },
          el("span", { class: "label" }, `stop ${i + 1}`),
          el("span", { class: "state" }, "to come")),
        el("div", { class: "thumb-box" }, el("img", { class: "thumb", alt: `stop ${i + 1}'s first frame`, hidden: true })),
        el("canvas", { class: "hist", "aria-label": `stop ${i + 1}'s histogram` }),
        el("div", { class: "stats" },
          el("span", { class: "exposure" }),
          el("span", { class: "clipped" }),
          el("span", { class: "dark" }),
          el("span", { class: "attempts" })),
        el("ul", { class: "warnings" }))
    );
  }
  return list.querySelector(`.stop[data-stop="${n}"]`);
}

/** A capture progress event: a stop starts, or a stop has landed. */
function captureProgress(p) {
  const n = num(p.stop);
  if (n === null) return;
  if (num(p.stops) !== null && p.stops > cap.stops) {
    cap.stops = p.stops;
    stopRow(p.stops - 1); // every stop's row, so the operator sees how many remain
  }
  const row = stopRow(n);
  row.querySelector(".label").textContent = `${n + 1}/${p.stops || "?"}: ${p.label || ""}`;
  // Stops before this one that this page saw nothing of (it opened mid-capture).
  for (const earlier of $("progress").querySelectorAll(".stop")) {
    const state = earlier.querySelector(".state");
    if (Number(earlier.dataset.stop) < n && state.textContent === "to come") state.textContent = "shot before this page opened";
  }
  const state = row.querySelector(".state");
  if (!p.landed) {
    for (const other of $("progress").querySelectorAll(".stop.active")) other.classList.remove("active");
    row.classList.add("active");
    state.textContent = "shooting…";
    if (!FINAL.has(cap.status) && cap.status !== "waiting") setJobState("started", `capturing stop ${n + 1} of ${p.stops} (${p.label})`);
    return;
  }
  // Landed: its first frame is kept.
  row.classList.remove("active");
  row.classList.add("landed");
  state.textContent = "landed";
  const thumb = row.querySelector(".thumb");
  thumb.src = `/api/jobs/${encodeURIComponent(cap.job)}/stops/${encodeURIComponent(n)}.jpg`;
  thumb.hidden = false;
  row.querySelector(".exposure").textContent = num(p.exposure_s) ? `frame ${fmtExposure(p.exposure_s)}` : "";
  const clipped = row.querySelector(".clipped");
  clipped.textContent = `clipped ${fmtPct(p.clipped)}`;
  clipped.dataset.high = num(p.clipped) > 0.01 ? "true" : "false";
  row.querySelector(".dark").textContent = num(p.dark) !== null ? `dark ${fmtPct(p.dark)}` : "";
  const attempts = num(p.attempts);
  row.querySelector(".attempts").textContent =
    attempts === null ? "" : attempts > 1 ? `settled after ${attempts} tries` : "settled at once";
  row.querySelector(".warnings").replaceChildren(...(Array.isArray(p.warnings) ? p.warnings : []).map((w) => el("li", null, String(w))));
  const canvas = row.querySelector(".hist");
  histograms.set(canvas, (Array.isArray(p.histogram) ? p.histogram : []).map((c) => num(c) || 0));
  drawHistogram(canvas);
}

/** The histograms drawn, by canvas (redrawn on resize and colour-scheme change). */
const histograms = new WeakMap();

/**
 * A stop's histogram: 64 bins from code 0 to full scale, log height (a few
 * clipped pixels still show), the clip end marked in red.
 */
function drawHistogram(canvas) {
  const counts = histograms.get(canvas);
  if (!counts || canvas.clientWidth === 0) return; // not shown now: drawn when shown
  const { ctx, w, h } = prepareCanvas(canvas);
  const bins = counts.length;
  if (!bins) return;
  const max = Math.max(1, ...counts);
  const height = (c) => (Math.log1p(Math.max(0, c)) / Math.log1p(max)) * (h - 4);
  const barW = w / bins;
  const histColour = cssColor("--hist");
  const clipColour = cssColor("--clip");
  for (let i = 0; i < bins; i += 1) {
    const bh = height(counts[i]);
    ctx.fillStyle = i === bins - 1 ? clipColour : histColour;
    ctx.fillRect(i * barW, h - bh, Math.max(1, barW - 0.5), bh);
  }
  // The clip end: a red line at full scale.
  ctx.fillStyle = clipColour;
  ctx.fillRect(w - 2, 0, 2, h);
}

function redrawHistograms() {
  for (const canvas of $("progress").querySelectorAll("canvas.hist")) drawHistogram(canvas);
}

function setUpCapture() {
  const mode = $("capture-mode");
  const syncMode = () => {
    $("capture-stops-field").hidden = mode.value !== "custom";
  };
  mode.addEventListener("change", syncMode);
  syncMode();
  $("capture-form").addEventListener("submit", startCapture);
  $("capture-cancel").addEventListener("click", cancelCapture);
  $("nd-done").addEventListener("click", confirmNd);
  updateCaptureButtons();
}

/**
 * Status can tell what the events did not (the page opened mid-capture, or
 * the stream dropped): which job has the camera, what it waits for, and
 * whether the job followed is gone.
 */
function syncJobsFromStatus(s, askedAt) {
  const r = s.running;
  const p = r && r.progress && typeof r.progress === "object" ? r.progress : null;
  if (r && p && num(p.views) !== null) calibJobs.add(r.id);
  // A capture running that this page does not follow yet (the page opened
  // mid-capture, or ctl started it): follow it, once it shows it is a
  // capture (a stop's progress, or an ND filter asked for).
  const isCapture = (p && num(p.stop) !== null) || (r && num(r.nd_od) !== null);
  if (r && isCapture && !calibJobs.has(r.id) && r.id !== cap.job && !capActive()) {
    followCapture(r.id);
    setJobState("started", "capturing");
  }
  if (r && r.id === cap.job) {
    if (p && num(p.stop) !== null) {
      const row = $("progress").querySelector(`.stop[data-stop="${p.stop}"]`);
      if (!row || (p.landed && !row.classList.contains("landed"))) captureProgress(p);
    }
    // The ND prompt, when this answer is newer than the prompt's last change.
    if (askedAt > cap.ndChangedAt) {
      const waitingNd = num(r.nd_od) !== null;
      if (waitingNd && $("nd-prompt").hidden) {
        setJobState("waiting", `waiting: ${r.waiting || "fit the ND filter"}`);
        showNdPrompt({ od: r.nd_od, reason: r.waiting });
      } else if (!waitingNd && !$("nd-prompt").hidden) {
        showNdPrompt(null);
      }
    }
  }
  // The followed job is nowhere (not running, processing or queued) in two
  // polls asked after it was known: it finished while no event came.
  if (capActive() && askedAt > cap.knownAt + 500) {
    const listed = (r && r.id === cap.job) || (s.processing || []).includes(cap.job) || (s.queued || []).includes(cap.job);
    cap.missing = listed ? 0 : cap.missing + 1;
    if (cap.missing >= 2) {
      setJobState("done", "finished (no word came: see the Check tab)");
      showNdPrompt(null);
      refreshCaptures();
    }
  }
  if (calib.job && !FINAL.has(calib.status) && askedAt > calib.knownAt + 500) {
    const listed = (r && r.id === calib.job) || (s.queued || []).includes(calib.job) || (s.processing || []).includes(calib.job);
    calib.missing = listed ? 0 : calib.missing + 1;
    if (calib.missing >= 2) setCalibState("done", "finished");
  }
  updateCaptureButtons();
}
