// The people chooser (issue 10): clicking a person's outline on the frame presses that
// person's button (the buttons are plain forms and work without this script).
(function () {
  "use strict";
  document.querySelectorAll("#people .person-box").forEach(function (box) {
    var button = document.getElementById("person-" + box.getAttribute("data-person"));
    if (!button || button.disabled) { return; }
    box.classList.add("choosable");
    box.addEventListener("click", function () { button.click(); });
  });
})();
