/*
 * lightprobe operator page: status polling (every 2 s, whatever the tab)
 * and the event stream (job states, progress, new captures, devices).
 *
 * A classic script: it shares the global scope with the page's other
 * scripts, loaded in order by index.html (the list: common.js).
 */
"use strict";

/* =====================================================================
 * Status: polled every 2 s whatever the tab (the header follows it); the
 * Status tab is drawn from the same answer.
 * ===================================================================== */

const statusPoll = {
  timer: null,
  inFlight: false,
  last: null, // the latest status answer
  again: false, // a poll was asked for while one was in flight
};

/** Polls status now (or after `delay` ms), then every 2 s. */
function pollStatusSoon(delay = 300) {
  if (session.loggedOut) return;
  clearTimeout(statusPoll.timer);
  statusPoll.timer = setTimeout(pollStatus, delay);
}

async function pollStatus() {
  clearTimeout(statusPoll.timer);
  if (session.loggedOut) return;
  if (statusPoll.inFlight) {
    statusPoll.again = true;
    return;
  }
  statusPoll.inFlight = true;
  const askedAt = performance.now();
  const s = await apiGet("/api/status");
  statusPoll.inFlight = false;
  if (s.ok) {
    statusPoll.last = s;
    setDaemonState(s.state);
    showMessage($("status-error"), "");
    // The camera off the bus is worth a banner in every tab.
    const gone = s.camera && !s.camera.present;
    banner.set("camera", gone ? `The camera is not on the USB bus (${s.camera.usb || "camera"}): check its cable.` : null);
    renderStatusTab(s);
    syncJobsFromStatus(s, askedAt);
    if (!session.ready) {
      // The first answer: the login is good; start what waited for it.
      session.ready = true;
      loginEvidence.remember();
      $("aim-placeholder").textContent = "Waiting for the camera's first picture…";
      aimStart();
      if (currentTab === "check") refreshCaptures();
    }
    if (!events.source && !events.retry) connectEvents();
  } else if (!session.loggedOut) {
    showMessage($("status-error"), s.error);
  }
  if (session.loggedOut) return;
  const next = statusPoll.again ? 0 : s.offline ? 3000 : 2000;
  statusPoll.again = false;
  statusPoll.timer = setTimeout(pollStatus, next);
}

/* =====================================================================
 * The event stream: job states, progress, new captures, devices.
 * ===================================================================== */

const events = {
  source: null, // the EventSource while open
  retry: null, // the timer of a reconnection
};

/** Opens the stream (status has answered, so the login is good). */
function connectEvents() {
  if (events.source || session.loggedOut || typeof EventSource === "undefined") return;
  const source = new EventSource("/api/events");
  events.source = source;
  source.addEventListener("open", () => {
    setLive(true);
    banner.set("daemon", null); // back after a "stopping"
    // Catch up on what happened while the stream was down.
    pollStatusSoon(0);
    if (currentTab === "check") refreshCaptures();
  });
  source.addEventListener("message", (m) => {
    let ev = null;
    try {
      ev = JSON.parse(m.data);
    } catch (e) {
      return; // not JSON: ignored
    }
    if (ev && typeof ev === "object") handleEvent(ev);
  });
  source.addEventListener("error", () => {
    setLive(false);
    // The browser reconnects by itself after a dropped stream; once it
    // gives up (CLOSED: an error status, e.g. 401), ask status first.
    if (source.readyState === EventSource.CLOSED) {
      source.close();
      events.source = null;
      clearTimeout(events.retry);
      events.retry = setTimeout(() => {
        events.retry = null;
        pollStatus(); // it reopens the stream when status answers
      }, 3000);
    }
  });
}

function stopEvents() {
  clearTimeout(events.retry);
  events.retry = null;
  if (events.source) events.source.close();
  events.source = null;
  setLive(false);
}

function setLive(live) {
  const dot = $("events-state");
  dot.dataset.live = live ? "true" : "false";
  dot.textContent = live ? "live updates: on" : "live updates: off";
}

/**
 * The latest job events, kept so that a job this page just started can
 * catch up: the stream often brings its first events before the POST's
 * answer names the job.
 */
const recentJobEvents = [];

/** The kept events of job `id`, in order. */
const recentEventsOf = (id) => recentJobEvents.filter((ev) => ev.id === id);

/** One event from the daemon. */
function handleEvent(ev) {
  if (ev.event === "job" || ev.event === "progress") {
    recentJobEvents.push(ev);
    if (recentJobEvents.length > 64) recentJobEvents.shift();
  }
  switch (ev.event) {
    case "job":
      onJobEvent(ev);
      break;
    case "progress":
      if (num(ev.views) !== null) {
        calibJobs.add(ev.id);
        calibProgress(ev);
      } else if (num(ev.stop) !== null) {
        if (ev.id !== cap.job && !capActive()) followCapture(ev.id);
        if (ev.id === cap.job) captureProgress(ev);
      }
      break;
    case "calibration":
      calibJobs.add(ev.id);
      calibResult(ev);
      break;
    case "illumination":
      refreshCaptures();
      break;
    case "device":
      onDeviceEvent(ev);
      break;
    case "stopping":
      banner.set("daemon", "The daemon is stopping. This page reconnects when it is back.");
      break;
    default:
      break; // an event this page does not know: ignored
  }
}

/**
 * Whether a job event of a job this page did not start shows it is a
 * capture (a calibration's events look the same until then): it asks for
 * an ND filter, or has a capture to process. Its stops' progress events
 * show it too.
 */
const isCaptureEvent = (ev) => (ev.status === "waiting" && num(ev.nd_od) !== null) || Boolean(ev.capture);

function onJobEvent(ev) {
  if (calibJobs.has(ev.id) || ev.id === calib.job) {
    calibJobEvent(ev);
  } else if (ev.id === cap.job) {
    captureJobEvent(ev);
  } else if (!capActive() && isCaptureEvent(ev)) {
    // A capture started elsewhere (ctl, another tablet): follow it here.
    followCapture(ev.id);
    captureJobEvent(ev);
  }
  // The header: a job has the camera, or processing; status confirms soon.
  if (ev.status === "started" || ev.status === "waiting" || ev.status === "retrying") setDaemonState("capturing");
  else if (ev.status === "processing") setDaemonState("processing");
  if (FINAL.has(ev.status)) refreshCaptures();
  pollStatusSoon();
}

function onDeviceEvent(ev) {
  if (ev.device === "camera" && ev.state === "removed") {
    banner.set("camera", `The camera is not on the USB bus (${ev.usb || "camera"}): check its cable.`);
  } else if (ev.device === "camera") {
    banner.set("camera", null);
  }
  pollStatusSoon();
}
