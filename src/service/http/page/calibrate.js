/*
 * lightprobe operator page: the Calibrate tab.
 *
 * A classic script: it shares the global scope with the page's other
 * scripts, loaded in order by index.html (the list: common.js).
 */
"use strict";

/* =====================================================================
 * Calibrate: a live calibration with the board; where it has been seen,
 * where the next view is needed, and the result.
 * ===================================================================== */

/** The calibration this page follows. */
const calib = {
  job: null,
  status: null,
  knownAt: 0,
  missing: 0,
  coverage: null, // the latest coverage
};

async function startCalibration(e) {
  e.preventDefault();
  const error = $("calib-error");
  const board = $("calib-board").value.trim();
  const views = Number($("calib-views").value);
  if (!/^[a-z]+:/i.test(board)) {
    showMessage(error, "Give the board as chessboard:COLSxROWS:SQUARE, e.g. chessboard:9x6:0.025.");
    return;
  }
  if (!Number.isInteger(views) || views < 4 || views > 200) {
    showMessage(error, "Views must be a whole number from 4 to 200 (20 is usual).");
    return;
  }
  showMessage(error, "");
  const button = $("calib-start");
  button.disabled = true;
  const r = await apiPost({ cmd: "calibrate", board, views });
  button.disabled = false;
  if (!r.ok) {
    showMessage(error, `The calibration was not started: ${r.error}`);
    return;
  }
  calib.job = r.job;
  calib.knownAt = performance.now();
  calib.missing = 0;
  calib.coverage = null;
  calibJobs.add(r.job);
  $("calib-progress").textContent = `0 of ${views} views`;
  $("calib-next").textContent = "";
  $("calib-result").replaceChildren();
  setCalibState("queued", r.ahead > 0 ? `queued, ${plural(r.ahead, "job", "jobs")} ahead` : "queued");
  drawCoverage();
  // Its first events may have come before this answer.
  for (const ev of recentEventsOf(r.job)) {
    if (ev.event === "job") calibJobEvent(ev);
    else if (num(ev.views) !== null) calibProgress(ev);
  }
  pollStatusSoon();
}

function setCalibState(status, words) {
  calib.status = status;
  const line = $("calib-state");
  line.dataset.status = status;
  line.replaceChildren(el("strong", null, calib.job || "job"), `: ${words}`);
}

/** A job event for a calibration. */
function calibJobEvent(ev) {
  if (ev.id !== calib.job) {
    // A calibration started elsewhere (another tablet, ctl): follow it if idle here.
    if (calib.job && !FINAL.has(calib.status)) return;
    calib.job = ev.id;
    calib.knownAt = performance.now();
    calib.missing = 0;
  }
  const words = {
    queued: "queued",
    started: "collecting views: move the board",
    waiting: `waiting${ev.reason ? `: ${ev.reason}` : ""}`,
    retrying: `retrying${ev.reason ? `: ${ev.reason}` : ""}`,
    processing: "solving",
    done: "done",
    failed: `failed: ${ev.error || "no reason given"}`,
    cancelled: `cancelled${ev.error ? `: ${ev.error}` : ""}`,
  }[ev.status] || String(ev.status);
  setCalibState(ev.status, words);
}

/** A calibration progress event: views so far, and the coverage. */
function calibProgress(ev) {
  if (ev.id !== calib.job) {
    calib.job = ev.id;
    calib.knownAt = performance.now();
    calib.missing = 0;
    setCalibState("started", "collecting views: move the board");
  }
  $("calib-progress").textContent = `${ev.views} of ${ev.of} views`;
  if (ev.coverage && typeof ev.coverage === "object") calib.coverage = ev.coverage;
  const next = calib.coverage ? calib.coverage.next : null;
  $("calib-next").textContent = Array.isArray(next)
    ? `next view: ${placeWords(next[0], next[1])}`
    : calib.coverage ? "every part of the frame has corners" : "";
  drawCoverage();
}

/** Fractions of width and height in words: "top right", "middle left", "centre". */
function placeWords(fx, fy) {
  const across = fx < 1 / 3 ? "left" : fx < 2 / 3 ? "centre" : "right";
  const down = fy < 1 / 3 ? "top" : fy < 2 / 3 ? "middle" : "bottom";
  if (down === "middle" && across === "centre") return "centre";
  return `${down} ${across}`;
}

/**
 * The coverage grid: cols × rows over the frame, cells shaded by the
 * corners seen in them, empty cells highlighted (they still need the
 * board), and the next view's place marked with a ring.
 */
function drawCoverage() {
  const canvas = $("calib-coverage");
  const controls = statusPoll.last && statusPoll.last.controls;
  if (controls && num(controls.width) && num(controls.height)) {
    canvas.style.aspectRatio = `${controls.width} / ${controls.height}`;
  }
  if (canvas.clientWidth === 0) return; // not shown: drawn when the tab shows
  const { ctx, w, h } = prepareCanvas(canvas);
  const cov = calib.coverage;
  const cols = cov && num(cov.cols) ? cov.cols : 8;
  const rows = cov && num(cov.rows) ? cov.rows : 6;
  const cells = cov && Array.isArray(cov.cells) ? cov.cells : [];
  const max = Math.max(1, ...cells.map((c) => num(c) || 0));
  const cw = w / cols;
  const ch = h / rows;
  const accent = cssColor("--accent");
  const empty = cssColor("--empty");
  const fg = cssColor("--fg");
  const line = cssColor("--line");
  ctx.font = `${Math.max(11, Math.min(cw, ch) / 4)}px system-ui, sans-serif`;
  ctx.textAlign = "center";
  ctx.textBaseline = "middle";
  for (let j = 0; j < rows; j += 1) {
    for (let i = 0; i < cols; i += 1) {
      const count = num(cells[j * cols + i]) || 0;
      const x = i * cw;
      const y = j * ch;
      if (count > 0) {
        ctx.globalAlpha = 0.2 + (0.75 * count) / max;
        ctx.fillStyle = accent;
        ctx.fillRect(x, y, cw, ch);
        ctx.globalAlpha = 1;
        ctx.fillStyle = fg;
        ctx.fillText(String(count), x + cw / 2, y + ch / 2);
      } else if (cov) {
        // Empty: highlighted, the board is still needed here.
        ctx.globalAlpha = 0.18;
        ctx.fillStyle = empty;
        ctx.fillRect(x, y, cw, ch);
        ctx.globalAlpha = 1;
        ctx.strokeStyle = empty;
        ctx.lineWidth = 2;
        ctx.setLineDash([5, 4]);
        ctx.strokeRect(x + 3, y + 3, cw - 6, ch - 6);
        ctx.setLineDash([]);
      }
    }
  }
  // The grid lines.
  ctx.strokeStyle = line;
  ctx.lineWidth = 1;
  ctx.beginPath();
  for (let i = 1; i < cols; i += 1) {
    ctx.moveTo(i * cw, 0);
    ctx.lineTo(i * cw, h);
  }
  for (let j = 1; j < rows; j += 1) {
    ctx.moveTo(0, j * ch);
    ctx.lineTo(w, j * ch);
  }
  ctx.stroke();
  if (!cov) {
    ctx.fillStyle = cssColor("--muted");
    ctx.font = "16px system-ui, sans-serif";
    ctx.fillText("The frame: cells fill in as the board is seen", w / 2, h / 2);
    return;
  }
  // The next view's place: a ring.
  const next = Array.isArray(cov.next) ? cov.next : null;
  if (next) {
    const x = next[0] * w;
    const y = next[1] * h;
    const r = Math.min(cw, ch) * 0.7;
    ctx.strokeStyle = cssColor("--bad");
    ctx.lineWidth = 4;
    ctx.beginPath();
    ctx.arc(x, y, r, 0, 2 * Math.PI);
    ctx.stroke();
    ctx.beginPath();
    ctx.arc(x, y, 4, 0, 2 * Math.PI);
    ctx.fillStyle = cssColor("--bad");
    ctx.fill();
  }
}

/** The calibration's result. */
function calibResult(ev) {
  const r = ev.result || {};
  const px = (v) => (num(v) !== null ? `${v.toFixed(2)} px` : "—");
  const dl = el("dl");
  fillList(dl, [
    ["fx", px(r.fx)],
    ["fy", px(r.fy)],
    ["cx", px(r.cx)],
    ["cy", px(r.cy)],
    ["RMS reprojection error", num(r.rms_px) !== null ? `${r.rms_px.toFixed(3)} px (lower is better)` : "—"],
    ["Views used", String(r.views ?? "—")],
    ["Saved in", r.dir ? `${r.dir} (camera.yml)` : "—"],
  ]);
  $("calib-result").replaceChildren(el("h2", null, "Result"), dl);
}

async function cancelCalibration() {
  const request = calib.job && !FINAL.has(calib.status) ? { cmd: "cancel", id: calib.job } : { cmd: "cancel" };
  const r = await apiPost(request);
  showMessage($("calib-error"), r.ok ? "" : `Not cancelled: ${r.error}`);
  pollStatusSoon();
}

function setUpCalibrate() {
  $("calib-form").addEventListener("submit", startCalibration);
  $("calib-cancel").addEventListener("click", cancelCalibration);
}
