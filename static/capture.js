// Phone capture: record the camera with MediaRecorder and sample the phone's gravity through the
// recording, with the screen orientation, then upload both (the samples first, for a token; the
// video with that token). Gravity comes from GravitySensor where the browser has it, else from
// DeviceMotionEvent.accelerationIncludingGravity (iOS asks for permission first). Each sample is
// [t_ms since recording started, x, y, z (m/s², the phone's own axes), screen angle (deg)].
// No motion sensor: the video is recorded and uploaded anyway (calibrated from the box).
(function () {
  "use strict";
  const form = document.getElementById("capture-form");
  if (!form) return;
  const $ = (id) => document.getElementById(id);
  const preview = $("capture-preview");
  const startBtn = $("capture-start"), recordBtn = $("capture-record"), stopBtn = $("capture-stop");
  const csrf = $("capture-csrf").value;
  let stream = null, recorder = null, chunks = [], samples = [], recording = false, t0 = 0;
  let source = "", sensor = null, first = null, moved = false;

  function say(id, text) { $(id).textContent = text; }
  function angle() {
    if (screen.orientation && typeof screen.orientation.angle === "number") return screen.orientation.angle;
    return typeof window.orientation === "number" ? window.orientation : 0;
  }
  function orientationName() {
    return screen.orientation && screen.orientation.type ? screen.orientation.type : String(angle());
  }
  function push(x, y, z) {
    if (!recording || x === null || y === null || z === null) return;
    const a = angle();
    samples.push([Math.round(performance.now() - t0), x, y, z, a]);
    const n = Math.hypot(x, y, z) || 1;
    const u = [x / n, y / n, z / n];
    if (!first) first = u;
    else if (!moved && first[0] * u[0] + first[1] * u[1] + first[2] * u[2] < Math.cos(2 * Math.PI / 180)) {
      moved = true;
      say("capture-status", "The phone moved while recording: only its steady part calibrates the camera.");
    }
    say("capture-samples", String(samples.length));
    say("capture-orientation", orientationName());
  }
  function onMotion(ev) {
    const g = ev.accelerationIncludingGravity;
    if (g) push(g.x, g.y, g.z);
  }

  async function startSensor() {
    // iOS 13+: motion data only after the user allows it, asked from a tap.
    if (typeof DeviceMotionEvent !== "undefined" && typeof DeviceMotionEvent.requestPermission === "function") {
      try {
        if (await DeviceMotionEvent.requestPermission() !== "granted") {
          say("capture-sensor", "motion access refused: calibrated from the box instead");
          return;
        }
      } catch (e) {
        say("capture-sensor", "motion access unavailable: calibrated from the box instead");
        return;
      }
    }
    if ("GravitySensor" in window) {
      try {
        sensor = new window.GravitySensor({ frequency: 30 });
        sensor.addEventListener("reading", () => push(sensor.x, sensor.y, sensor.z));
        sensor.addEventListener("error", () => { sensor = null; useMotion(); });
        sensor.start();
        source = "gravitysensor";
        say("capture-sensor", "gravity sensor");
        return;
      } catch (e) { sensor = null; }
    }
    useMotion();
  }
  function useMotion() {
    if (typeof DeviceMotionEvent === "undefined") {
      source = "";
      say("capture-sensor", "none: calibrated from the box instead");
      return;
    }
    source = "devicemotion";
    window.addEventListener("devicemotion", onMotion);
    say("capture-sensor", "device motion");
  }

  startBtn.addEventListener("click", async function () {
    say("capture-error", "");
    if (!navigator.mediaDevices || !navigator.mediaDevices.getUserMedia) {
      say("capture-error", "This browser cannot use the camera here (it needs HTTPS).");
      return;
    }
    try {
      await startSensor();
      stream = await navigator.mediaDevices.getUserMedia({ video: { facingMode: "environment" }, audio: false });
    } catch (e) {
      say("capture-error", "The camera could not be started: " + (e && e.message ? e.message : e));
      return;
    }
    startBtn.disabled = true;
    // Record is offered once the preview shows the camera, not before its first frame.
    preview.addEventListener("loadedmetadata", () => { recordBtn.disabled = false; }, { once: true });
    preview.srcObject = stream;
    say("capture-orientation", orientationName());
  });

  function pickType() {
    const types = ["video/webm;codecs=vp8", "video/webm", "video/mp4"];
    for (const t of types) if (window.MediaRecorder && MediaRecorder.isTypeSupported(t)) return t;
    return "";
  }

  recordBtn.addEventListener("click", function () {
    const type = pickType();
    chunks = []; samples = []; first = null; moved = false;
    try {
      recorder = type ? new MediaRecorder(stream, { mimeType: type }) : new MediaRecorder(stream);
      recorder.ondataavailable = (e) => { if (e.data && e.data.size) chunks.push(e.data); };
      recorder.onstop = upload;
      t0 = performance.now();
      recording = true;
      recorder.start(1000);
    } catch (e) {
      recording = false;
      say("capture-error", "Recording could not start: " + (e && e.message ? e.message : e) + ". Reload the page and try again.");
      return;
    }
    recordBtn.disabled = true;
    stopBtn.disabled = false;
    say("capture-status", "Recording…");
  });

  stopBtn.addEventListener("click", function () {
    recording = false;
    stopBtn.disabled = true;
    recorder.stop();
    stream.getTracks().forEach((t) => t.stop());
    if (sensor) sensor.stop();
    window.removeEventListener("devicemotion", onMotion);
  });

  async function post(url, body, type) {
    const r = await fetch(url, { method: "POST", body: body, credentials: "same-origin",
      headers: { "X-CSRF-Token": csrf, "Content-Type": type } });
    const data = await r.json().catch(() => ({ ok: false, error: "The server's answer was unreadable." }));
    if (!r.ok || !data.ok) throw new Error(data.error || ("HTTP " + r.status));
    return data;
  }

  async function upload() {
    const type = (recorder && recorder.mimeType) || "video/webm";
    const blob = new Blob(chunks, { type: type });
    const ext = type.indexOf("mp4") >= 0 ? "mp4" : "webm";
    say("capture-status", "Uploading…");
    try {
      let token = "";
      if (samples.length) {
        const doc = { source: source, samples: samples, orientation: orientationName(),
          user_agent: navigator.userAgent };
        token = (await post(form.dataset.gravityUrl, JSON.stringify(doc), "application/json")).token;
      }
      const q = new URLSearchParams({ hand: $("capture-hand").value, side: $("capture-side").value,
        block_count: $("capture-blocks").value, filename: "capture." + ext, gravity: token });
      const done = await post(form.dataset.uploadUrl + "?" + q.toString(), blob, type.split(";")[0]);
      window.location.assign(done.url);
    } catch (e) {
      say("capture-error", "Upload failed: " + e.message);
      say("capture-status", "");
    }
  }
})();
