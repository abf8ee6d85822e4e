// BBT Vision pages: streamed upload with a progress bar, live processing status, Plotly figures.
// The Content-Security-Policy allows no inline script or style, so behaviour that templates
// would write inline is declared with data attributes and applied here:
//   <form data-confirm="Delete …?">  asks before submitting;
//   <div data-width="42">            gets width: 42% (progress bars).
(function () {
  "use strict";
  const csrf = document.querySelector('meta[name="csrf-token"]').content;

  document.querySelectorAll("form[data-confirm]").forEach(function (f) {
    f.addEventListener("submit", function (ev) {
      if (!window.confirm(f.dataset.confirm)) ev.preventDefault();
    });
  });
  document.querySelectorAll("[data-width]").forEach(function (el) {
    const pct = parseFloat(el.dataset.width);
    if (isFinite(pct)) el.style.width = Math.max(0, Math.min(100, pct)) + "%";
  });

  // Print buttons (no inline onclick under the CSP).
  document.querySelectorAll("[data-print]").forEach(function (b) {
    b.addEventListener("click", function () { window.print(); });
  });

  // Upload defaults: the tested hand is the patient's affected one (side MI), and choosing the
  // other hand sets LI; without an affected side, the dominant hand is preselected.
  const defaults = document.getElementById("upload-defaults");
  const handSel = document.querySelector("#upload-form select[name=hand]");
  const sideSel = document.querySelector("#upload-form select[name=side]");
  if (defaults && handSel) {
    const affected = defaults.dataset.affected;
    const first = affected || defaults.dataset.dominant;
    if (first) handSel.value = first;
    const follow = function () {
      if (affected && sideSel) sideSel.value = handSel.value === affected ? "MI" : "LI";
    };
    follow();
    handSel.addEventListener("change", follow);
  }

  // The upload bar (in the upload form) is a progress bar for assistive technology too.
  document.querySelectorAll(".upload-bar").forEach(function (b) {
    b.setAttribute("role", "progressbar");
    b.setAttribute("aria-label", "Upload progress");
    b.setAttribute("aria-valuemin", "0");
    b.setAttribute("aria-valuemax", "100");
    b.setAttribute("aria-valuenow", "0");
  });

  // Upload: the raw file is the request body (the server streams it to disk); fields in the URL.
  const form = document.getElementById("upload-form");
  if (form) {
    form.addEventListener("submit", function (ev) {
      ev.preventDefault();
      const file = document.getElementById("upload-file").files[0];
      const err = document.getElementById("upload-error");
      const bar = document.getElementById("upload-progress");
      const button = document.getElementById("upload-button");
      err.textContent = "";
      if (!file) { err.textContent = "Choose a video file."; return; }
      const params = new URLSearchParams();
      for (const el of form.elements) {
        if (el.name && el.name !== "file") params.set(el.name, el.value);
      }
      params.set("filename", file.name);
      const xhr = new XMLHttpRequest();
      xhr.open("POST", form.dataset.url + "?" + params.toString());
      xhr.setRequestHeader("X-CSRF-Token", csrf);
      xhr.setRequestHeader("Content-Type", "application/octet-stream");
      xhr.setRequestHeader("Accept", "application/json");
      xhr.upload.onprogress = function (e) {
        if (!e.lengthComputable) return;
        bar.style.width = (100 * e.loaded / e.total).toFixed(1) + "%";
        if (bar.parentElement) bar.parentElement.setAttribute("aria-valuenow", (100 * e.loaded / e.total).toFixed(0));
      };
      xhr.onload = function () {
        let body = {};
        try { body = JSON.parse(xhr.responseText); } catch (e) { body = {error: "Upload failed (" + xhr.status + ")."}; }
        if (xhr.status === 201 && body.ok) { window.location = body.url; return; }
        button.disabled = false;
        bar.style.width = "0%";
        err.textContent = body.error || body.detail || ("Upload failed (" + xhr.status + ").");
        if (body.existing_url) {
          const a = document.createElement("a");
          a.href = body.existing_url; a.textContent = " Open it.";
          err.appendChild(a);
        }
      };
      xhr.onerror = function () { button.disabled = false; err.textContent = "The connection was lost during the upload."; };
      button.disabled = true;
      xhr.send(file);
    });
  }

  // Processing status: poll until done or failed, then reload to show results.
  const status = document.getElementById("status");
  if (status && !["done", "failed"].includes(status.dataset.status)) {
    const fill = status.querySelector(".fill");
    const bar = status.querySelector("[role=progressbar]");
    const label = document.getElementById("status-label");
    const tick = function () {
      fetch(status.dataset.url, {headers: {Accept: "application/json"}, credentials: "same-origin"})
        .then(r => r.json())
        .then(s => {
          fill.style.width = (100 * s.progress).toFixed(0) + "%";
          if (bar) bar.setAttribute("aria-valuenow", (100 * s.progress).toFixed(0));
          fill.className = "fill " + s.status;
          label.textContent = s.label;
          status.dataset.status = s.status;
          if (s.finished) { window.location.reload(); } else { setTimeout(tick, 1000); }
        })
        .catch(() => setTimeout(tick, 3000));
    };
    setTimeout(tick, 500);
  }

  // Figures: every .plot carries its figure as JSON. Printing redraws them to the page width.
  window.addEventListener("load", function () {
    if (!window.Plotly) return;
    document.querySelectorAll(".plot[data-figure]").forEach(function (el) {
      const fig = JSON.parse(el.dataset.figure);
      window.Plotly.newPlot(el, fig.data, fig.layout, {responsive: true, displaylogo: false});
      el.dataset.rendered = "1";
    });
  });
  const resizePlots = function () {
    if (!window.Plotly) return;
    document.querySelectorAll(".plot[data-rendered]").forEach(function (el) {
      window.Plotly.Plots.resize(el);
    });
  };
  window.addEventListener("beforeprint", resizePlots);
  window.addEventListener("afterprint", resizePlots);
})();
