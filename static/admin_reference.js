// Admin reference pages: the build form counts the subjects ticked and enables Build only with
// enough of them; a .bbtref file is imported as the raw request body (like video uploads).
(function () {
  "use strict";
  const csrf = document.querySelector('meta[name="csrf-token"]').content;

  const build = document.getElementById("build-reference");
  if (build) {
    const min = parseInt(build.dataset.minSubjects || "2", 10);
    const button = document.getElementById("build-button");
    const count = document.getElementById("build-count");
    const why = document.getElementById("build-disabled-why");
    const update = function () {
      const subjects = new Set();
      build.querySelectorAll("input[name=recording_id]:checked").forEach(function (el) {
        subjects.add(el.dataset.subject);
      });
      const n = subjects.size;
      button.disabled = n < min;
      if (count) {
        count.textContent = n + (n === 1 ? " subject" : " subjects") + " ticked" +
          (n < min ? ": a reference needs at least " + min + "." : ".");
      }
      if (why) why.hidden = n >= min;
    };
    build.addEventListener("change", update);
    update();
  }

  const form = document.getElementById("import-form");
  if (form) {
    form.addEventListener("submit", function (ev) {
      ev.preventDefault();
      const file = document.getElementById("import-file").files[0];
      const err = document.getElementById("import-error");
      const button = document.getElementById("import-button");
      err.textContent = "";
      if (!file) { err.textContent = "Choose a .bbtref file."; return; }
      const params = new URLSearchParams({filename: file.name});
      if (document.getElementById("import-synthetic").checked) params.set("synthetic", "1");
      button.disabled = true;
      fetch(form.dataset.url + "?" + params.toString(), {
        method: "POST",
        body: file,
        credentials: "same-origin",
        headers: {"X-CSRF-Token": csrf, "Content-Type": "application/octet-stream",
                  "Accept": "application/json"},
      })
        .then(function (r) { return r.json().catch(function () { return {error: "Import failed (" + r.status + ")."}; }); })
        .then(function (body) {
          if (body.ok) { window.location = body.url; return; }
          button.disabled = false;
          err.textContent = body.error || body.detail || "Import failed.";
        })
        .catch(function () { button.disabled = false; err.textContent = "The connection was lost during the import."; });
    });
  }
})();
