/*
 * lightprobe operator page: the Check tab.
 *
 * A classic script: it shares the global scope with the page's other
 * scripts, loaded in order by index.html (the list: common.js).
 */
"use strict";

/* =====================================================================
 * Check: the newest 10 captures, newest first, with their pictures,
 * lighting model, lights, warnings, downloads, and a guarded delete.
 * ===================================================================== */

const check = {
  busy: false,
  again: false,
  nodes: new Map(), // capture id → its element (kept across refreshes)
};

/** Captures shown. */
const CHECK_COUNT = 10;

/** Refreshes the list (one refresh at a time; a request meanwhile runs after). */
async function refreshCaptures() {
  if (session.loggedOut) return;
  if (check.busy) {
    check.again = true;
    return;
  }
  check.busy = true;
  const r = await apiGet("/api/list");
  if (r.ok && Array.isArray(r.captures)) {
    showMessage($("captures-error"), "");
    renderCaptureList(r.captures.slice(-CHECK_COUNT).reverse());
  } else if (!session.loggedOut) {
    showMessage($("captures-error"), `The captures could not be listed: ${r.error}`);
  }
  check.busy = false;
  if (check.again) {
    check.again = false;
    refreshCaptures();
  }
}

/** Shows `entries` (newest first), reusing the elements of those already shown. */
function renderCaptureList(entries) {
  const box = $("captures");
  if (entries.length === 0) {
    check.nodes.clear();
    box.replaceChildren(el("p", { class: "note" }, "No captures yet: start one in the Capture tab."));
    return;
  }
  const keep = new Map();
  const nodes = entries.map((entry) => {
    let node = check.nodes.get(entry.id);
    // Made afresh when new, when its status changed, or when reading it failed before.
    if (!node || node.dataset.status !== entry.status || node.dataset.unread === "true") node = captureNode(entry);
    keep.set(entry.id, node);
    return node;
  });
  check.nodes = keep;
  box.replaceChildren(...nodes);
}

/** One capture's element; a complete one fills in its details as they come. */
function captureNode(entry) {
  const id = entry.id;
  const node = el("div", { class: "capture", "data-id": id, "data-status": entry.status },
    el("div", { class: "capture-head" },
      el("h3", { class: "id" }, id),
      el("span", { class: "badge status", "data-status": entry.status }, entry.status)),
    entry.label ? el("p", { class: "label" }, entry.label) : null,
    el("p", { class: "created note" },
      `Created ${fmtTime(entry.created_utc)}`,
      num(entry.frames) !== null ? `, ${plural(entry.frames, "frame", "frames")}` : ""));
  if (entry.status === "failed") {
    node.append(el("p", { class: "error" }, `Failed: ${entry.error || "no reason recorded"}`));
  } else {
    node.append(el("div", { class: "details" }, el("p", { class: "note" }, "Loading the capture…")));
    loadCaptureDetails(node, id);
  }
  node.append(deleteArea(node, id));
  return node;
}

/** The file's URL. */
const fileUrl = (id, file) => `/captures/${encodeURIComponent(id)}/${encodeURIComponent(file)}`;

/** The pictures a capture may have, by file name: [class, caption]. */
const PICTURES = [
  ["preview.png", "preview", "A virtual sphere lit by this probe, in the camera's view"],
  ["env.png", "probe", "The unwrapped probe (tone-mapped), lights marked"],
  ["response.png", "response", "The camera's recovered response"],
];

/** Fills a complete capture's details: get, then sh.json and lights.json. */
async function loadCaptureDetails(node, id) {
  const details = node.querySelector(".details");
  const r = await apiPost({ cmd: "get", id });
  if (!r.ok) {
    node.dataset.unread = "true"; // the next refresh tries again
    details.replaceChildren(el("p", { class: "error" }, `Cannot read this capture: ${r.error}`));
    return;
  }
  const files = Array.isArray(r.files) ? r.files : [];
  const has = (f) => files.includes(f);
  const manifest = r.manifest && typeof r.manifest === "object" ? r.manifest : {};
  const parts = [];

  // Pictures: only the files the capture has (a missing one would 404).
  const figures = PICTURES.filter(([file]) => has(file)).map(([file, cls, caption]) =>
    el("figure", null,
      el("a", { href: fileUrl(id, file), target: "_blank", rel: "noopener" },
        el("img", { class: cls, src: fileUrl(id, file), alt: caption, loading: "lazy" })),
      el("figcaption", null, caption)));
  if (figures.length) parts.push(el("div", { class: "images" }, figures));

  // Where the probe stood.
  const pos = manifest.probe && Array.isArray(manifest.probe.position_m) ? manifest.probe.position_m : null;
  if (pos && pos.every((v) => num(v) !== null)) {
    parts.push(el("p", { class: "position note" }, `Probe at x ${pos[0].toFixed(3)} m, y ${pos[1].toFixed(3)} m, z ${pos[2].toFixed(3)} m`));
  }

  // The lighting model and the lights, read from their own files.
  const model = el("p", { class: "model" });
  const lights = el("div", { class: "lights" });
  if (has("sh.json")) parts.push(model);
  if (has("lights.json")) parts.push(lights);

  // Warnings from the manifest.
  const warnings = Array.isArray(manifest.warnings) ? manifest.warnings : [];
  parts.push(el("ul", { class: "warnings" }, warnings.map((w) => el("li", null, String(w)))));

  // Downloads: the EXRs.
  const exrs = files.filter((f) => /\.exr$/i.test(f));
  if (exrs.length) {
    parts.push(el("p", { class: "downloads" }, el("span", { class: "note" }, "Download:"),
      exrs.map((f) => el("a", { class: "download", href: fileUrl(id, f), download: `${id}-${f}` }, f))));
  }
  details.replaceChildren(...parts);

  if (has("sh.json")) {
    model.textContent = "Lighting model: loading…";
    const sh = await apiGet(fileUrl(id, "sh.json"));
    model.textContent = sh.ok !== false && sh.model_description
      ? `Lighting model: ${sh.model_description}`
      : `Lighting model: ${sh.error || "not described"}`;
  }
  if (has("lights.json")) {
    lights.textContent = "Lights: loading…";
    const l = await apiGet(fileUrl(id, "lights.json"));
    renderLights(lights, l);
  }
}

/**
 * The lights found: how many, and each one's direction as azimuth and
 * elevation in degrees (elevation = asin(y), azimuth = atan2(x, −z)).
 */
function renderLights(box, l) {
  if (l.ok === false || !Array.isArray(l.lights)) {
    box.textContent = `Lights: ${l.error || "cannot be read"}`;
    return;
  }
  const deg = (rad) => (rad * 180) / Math.PI;
  const items = l.lights.map((light) => {
    const d = Array.isArray(light.direction) ? light.direction.map(Number) : [0, 0, 0];
    const len = Math.hypot(d[0], d[1], d[2]) || 1;
    const [x, y, z] = d.map((v) => v / len);
    const elevation = deg(Math.asin(Math.max(-1, Math.min(1, y))));
    const azimuth = deg(Math.atan2(x, -z));
    const sr = num(light.solid_angle);
    return el("li", null,
      `azimuth ${azimuth.toFixed(0)}°, elevation ${elevation.toFixed(0)}°`,
      sr !== null ? `, solid angle ${Number(sr.toPrecision(2))} sr` : "");
  });
  // replaceChildren would write a null as the text "null": leave it out.
  const list = items.length ? [el("ol", null, items)] : [];
  box.replaceChildren(
    el("span", null, l.lights.length === 0 ? "No separate lights found (all in the model)." : `${plural(l.lights.length, "light", "lights")}:`),
    ...list);
}

/** The delete button, which asks "Delete ID? [Yes, delete] [Keep]" in place. */
function deleteArea(node, id) {
  const ask = el("span", { class: "delete-ask", hidden: true },
    `Delete ${id}?`,
    el("button", { type: "button", class: "delete-confirm" }, "Yes, delete"),
    el("button", { type: "button", class: "delete-keep" }, "Keep"));
  const button = el("button", { type: "button", class: "delete danger" }, "Delete…");
  const error = el("p", { class: "error delete-error", hidden: true });
  const area = el("div", { class: "delete-area" }, button, ask, error);
  const confirm = ask.querySelector(".delete-confirm");
  const keep = ask.querySelector(".delete-keep");
  button.addEventListener("click", () => {
    button.hidden = true;
    ask.hidden = false;
    showMessage(error, "");
    keep.focus();
  });
  keep.addEventListener("click", () => {
    ask.hidden = true;
    button.hidden = false;
  });
  confirm.addEventListener("click", async () => {
    confirm.disabled = true;
    keep.disabled = true;
    const r = await apiPost({ cmd: "delete", id });
    confirm.disabled = false;
    keep.disabled = false;
    if (r.ok) {
      check.nodes.delete(id);
      node.remove();
      refreshCaptures();
      pollStatusSoon();
    } else {
      ask.hidden = true;
      button.hidden = false;
      showMessage(error, `Not deleted: ${r.error}`);
    }
  });
  return area;
}

function setUpCheck() {
  $("captures-refresh").addEventListener("click", refreshCaptures);
}
