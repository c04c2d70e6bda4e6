/*
 * lightprobe operator page: the tabs, and start-up (loaded last: it
 * starts the page).
 *
 * A classic script: it shares the global scope with the page's other
 * scripts, loaded in order by index.html (the list: common.js).
 */
"use strict";

/* =====================================================================
 * Tabs: one section shown at a time; the URL hash names it.
 * ===================================================================== */

const TABS = ["aim", "capture", "check", "calibrate", "status"];
let currentTab = null;

/** Shows tab `name` (one of TABS), starting and stopping its polling. */
function showTab(name) {
  if (!TABS.includes(name)) name = "aim";
  if (name === currentTab) return;
  currentTab = name;
  for (const tab of TABS) {
    const on = tab === name;
    $(tab).hidden = !on;
    const button = $(`tab-${tab}`);
    button.setAttribute("aria-selected", on ? "true" : "false");
    button.tabIndex = on ? 0 : -1;
  }
  // Keep the hash in step without scrolling to the section.
  if (location.hash !== `#${name}`) history.replaceState(null, "", `#${name}`);
  // Each tab's own refresh.
  if (name === "aim") aimStart();
  else aimStop();
  if (name === "check" && session.ready) refreshCaptures();
  if (name === "status") {
    if (statusPoll.last) renderStatusTab(statusPoll.last);
    pollStatusSoon(0);
  }
  if (name === "calibrate") drawCoverage();
  if (name === "capture") redrawHistograms();
}

/** The tab the URL hash names ("#capture"), or "aim". */
const tabFromHash = () => {
  const name = decodeURIComponent(location.hash.replace(/^#/, ""));
  return TABS.includes(name) ? name : "aim";
};

function setUpTabs() {
  for (const tab of TABS) $(`tab-${tab}`).addEventListener("click", () => showTab(tab));
  // Arrow keys move between tabs (the usual keyboard pattern for a tab list).
  document.querySelector(".tabs").addEventListener("keydown", (e) => {
    const step = e.key === "ArrowRight" ? 1 : e.key === "ArrowLeft" ? -1 : 0;
    if (!step) return;
    const next = TABS[(TABS.indexOf(currentTab) + step + TABS.length) % TABS.length];
    showTab(next);
    $(`tab-${next}`).focus();
  });
  window.addEventListener("hashchange", () => showTab(tabFromHash()));
}

/* =====================================================================
 * Start-up
 * ===================================================================== */

function start() {
  setUpTabs();
  setUpAim();
  setUpCapture();
  setUpCheck();
  setUpCalibrate();
  // Redraw canvases when their size or the colour scheme changes.
  let resizeTimer = null;
  window.addEventListener("resize", () => {
    clearTimeout(resizeTimer);
    resizeTimer = setTimeout(() => {
      redrawHistograms();
      drawCoverage();
    }, 150);
  });
  if (window.matchMedia) {
    const dark = window.matchMedia("(prefers-color-scheme: dark)");
    if (dark.addEventListener) dark.addEventListener("change", () => {
      redrawHistograms();
      drawCoverage();
    });
  }
  showTab(tabFromHash());
  // A hash in the URL makes the browser scroll to its section; the page
  // reads best from the top.
  window.addEventListener("load", () => window.scrollTo(0, 0));
  $("login-retry").addEventListener("click", retryLogin);
  if (loginEvidence.present()) pollStatus(); // the first status also opens the event stream
  else showLoggedOut("This browser has not logged in to the daemon yet.");
}

start();
