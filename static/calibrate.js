// Manual calibration: click the box's four top-rim corners on the calibration frame.
// Dots are drawn in the overlay's coordinates (the SVG's viewBox: the calibration's image size,
// or the frame's own size when unknown); the corners are posted in the JPEG frame's own pixels
// as "x1,y1,...,x4,y4" with the page's CSRF token (a plain form post).
(function () {
  "use strict";
  const img = document.getElementById("calib-img");
  const svg = document.getElementById("calib-svg");
  const form = document.getElementById("calib-form");
  if (!img || !svg) return;
  const NS = "http://www.w3.org/2000/svg";
  const clicks = document.getElementById("calib-clicks");
  let points = [];

  function ensureViewBox() {
    if (!svg.getAttribute("viewBox") && img.naturalWidth) {
      svg.setAttribute("viewBox", "0 0 " + img.naturalWidth + " " + img.naturalHeight);
    }
  }
  if (img.complete) ensureViewBox(); else img.addEventListener("load", ensureViewBox);
  if (!form) return;
  const field = document.getElementById("calib-corners");
  const count = document.getElementById("calib-count");
  const submit = document.getElementById("calib-submit");
  const next = document.getElementById("calib-next");
  const ORDER = ["front-left", "front-right", "back-right", "back-left"];

  function draw() {
    while (clicks.firstChild) clicks.removeChild(clicks.firstChild);
    const vb = svg.viewBox.baseVal;
    const r = Math.max(vb.width, vb.height) / 160;
    if (points.length > 1) {
      const line = document.createElementNS(NS, points.length === 4 ? "polygon" : "polyline");
      line.setAttribute("points", points.map(p => p[0] + "," + p[1]).join(" "));
      line.setAttribute("class", "clicked");
      clicks.appendChild(line);
    }
    points.forEach(function (p, i) {
      const dot = document.createElementNS(NS, "circle");
      dot.setAttribute("cx", p[0]); dot.setAttribute("cy", p[1]); dot.setAttribute("r", r);
      dot.setAttribute("class", "click");
      clicks.appendChild(dot);
      const label = document.createElementNS(NS, "text");
      label.setAttribute("x", p[0] + 1.5 * r); label.setAttribute("y", p[1] - 1.5 * r);
      label.setAttribute("font-size", 4 * r);
      label.setAttribute("class", "click-label");
      label.textContent = String(i + 1);
      clicks.appendChild(label);
    });
    const sx = img.naturalWidth / vb.width, sy = img.naturalHeight / vb.height;
    field.value = points.map(p => (p[0] * sx).toFixed(1) + "," + (p[1] * sy).toFixed(1)).join(",");
    count.textContent = String(points.length);
    if (next) next.textContent = points.length < 4 ? ORDER[points.length] : "done";
    submit.disabled = points.length !== 4;
  }

  svg.addEventListener("click", function (ev) {
    if (points.length >= 4) return;
    ensureViewBox();
    const pt = svg.createSVGPoint();
    pt.x = ev.clientX; pt.y = ev.clientY;
    const p = pt.matrixTransform(svg.getScreenCTM().inverse());
    points.push([p.x, p.y]);
    draw();
  });
  document.getElementById("calib-reset").addEventListener("click", function () {
    points = [];
    draw();
  });
})();
