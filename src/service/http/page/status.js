/*
 * lightprobe operator page: the Status tab.
 *
 * A classic script: it shares the global scope with the page's other
 * scripts, loaded in order by index.html (the list: common.js).
 */
"use strict";

/* =====================================================================
 * The Status tab: drawn from the status poll's answer (events.js).
 * ===================================================================== */

/** What a running job's latest progress event says, in words. */
function progressWords(p) {
  if (!p || typeof p !== "object") return "";
  if (num(p.stop) !== null) return `stop ${p.stop + 1} of ${p.stops} (${p.label})${p.landed ? ", landed" : ""}`;
  if (num(p.views) !== null) return `${p.views} of ${p.of} views`;
  return "";
}

/** Fills the Status tab's four lists. */
function renderStatusTab(s) {
  // Camera: the USB device as the daemon watches it, and the controls.
  const cam = [];
  const c = s.camera;
  if (c) {
    cam.push(["USB device", c.present ? "connected" : "NOT connected: check the cable", c.present ? "good" : "bad"]);
    cam.push(["Where", c.device || "—"]);
    cam.push(["USB id", c.usb || "—"]);
    cam.push(["Arrivals / removals / resets", `${c.arrivals} / ${c.removals} / ${c.resets}`]);
    if (c.error) cam.push(["USB bus", `cannot be listed: ${c.error}`, "bad"]);
  } else {
    cam.push(["USB device", "not watched (no USB id configured)"]);
  }
  const k = s.controls;
  if (k && typeof k === "object") {
    if (k.model) cam.push(["Model", k.model]);
    if (k.backend || k.id) cam.push(["Backend", [k.backend, k.id].filter(Boolean).join(", ")]);
    if (num(k.width) !== null) cam.push(["Size", `${k.width} × ${k.height} px`]);
    if (num(k.bit_depth) !== null) cam.push(["Bit depth", `${k.bit_depth} bit`]);
    if (typeof k.on_demand === "boolean") {
      cam.push(["Frames", k.on_demand ? "on demand (each frame fires the shutter)" : "streaming"]);
    }
    const l = k.limits || {};
    const emin = durationSecs(l.exposure_min);
    const emax = durationSecs(l.exposure_max);
    const estep = durationSecs(l.exposure_step);
    if (emin !== null || emax !== null) {
      cam.push(["Exposure", `${fmtSeconds(emin)} – ${fmtSeconds(emax)}${estep !== null ? ` (step ${fmtSeconds(estep)})` : ""}`]);
    }
    const fi = durationSecs(l.frame_interval);
    if (fi !== null && fi > 0) cam.push(["Frame interval", `${fmtSeconds(fi)} (${(1 / fi).toFixed(1)} frames/s)`]);
    if (num(l.gain_min) !== null) cam.push(["Gain", `${l.gain_min.toFixed(1)} – ${num(l.gain_max) !== null ? l.gain_max.toFixed(1) : "?"} ×`]);
    if (typeof l.nd_available === "boolean") cam.push(["ND filter", l.nd_available ? "can be asked for" : "none"]);
  } else {
    cam.push(["Controls", "not known until the camera is first opened"]);
  }
  const sh = s.shutter;
  if (sh) {
    cam.push(["Shutter port", `${sh.port}: ${sh.open ? "open" : "CLOSED"}`, sh.open ? null : "bad"]);
    cam.push(["Shots / openings / losses", `${sh.shots} / ${sh.opens} / ${sh.losses}`]);
    if (sh.error) cam.push(["Shutter error", sh.error, "bad"]);
  }
  fillList($("status-camera"), cam);

  // Jobs: what runs, what waits.
  const q = [["State", s.state || "—"]];
  const r = s.running;
  if (r) {
    q.push(["Running", [r.id, progressWords(r.progress)].filter(Boolean).join(": ")]);
    if (r.waiting) q.push(["Waiting for you", r.waiting, "bad"]);
  } else {
    q.push(["Running", "nothing"]);
  }
  q.push(["Processing", (s.processing || []).join(", ") || "none"]);
  q.push(["Queued", (s.queued || []).join(", ") || "none"]);
  q.push(["Done since start", String(s.done ?? "—")]);
  q.push(["Failed since start", String(s.failed ?? "—")]);
  fillList($("status-queue"), q);

  // Disk: room for more captures.
  const d = s.disk;
  if (d) {
    const mean = num(d.capture_bytes);
    fillList($("status-disk"), [
      ["Free", num(d.free_bytes) !== null ? `${(d.free_bytes / 1e9).toFixed(d.free_bytes < 1e10 ? 2 : 1)} GB` : "—"],
      ["Captures on disk", String(d.captures)],
      ["Mean size", mean !== null ? `${(mean / 1e6).toFixed(1)} MB per capture` : "— (no capture yet)"],
      ["Room for", num(d.fit) !== null ? `about ${d.fit} more captures` : "— (no capture yet)", num(d.fit) !== null && d.fit < 5 ? "bad" : null],
    ]);
  } else {
    fillList($("status-disk"), [["Captures folder", "its disk cannot be read"]]);
  }

  // The daemon itself.
  fillList($("status-version"), [
    ["Version", s.version || "—"],
    ["Up for", fmtUptime(s.uptime_s)],
    ["Live update clients", String(s.subscribers ?? "—")],
  ]);
}
