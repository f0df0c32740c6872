/* stridelab researcher pages: copy buttons and live precompute-job progress.
   Loaded from /static (CSP script-src 'self'); no inline scripts anywhere. */
(function () {
  "use strict";


  // The precompute form offers only the injections and limit rules that fit the chosen source
  // (the server checks the same and names a misfit); the rad field only for a number.
  function bindPrecomputeForm() {
    var source = document.getElementById("job-source");
    if (!source) return;
    var injection = document.getElementById("job-injection");
    var limit = document.getElementById("job-limit");
    var rad = document.getElementById("job-limit-rad");
    function fit(select, kind) {
      var current = select.options[select.selectedIndex];
      var first = null;
      Array.prototype.forEach.call(select.options, function (o) {
        var ok = (o.getAttribute("data-for") || "").split(" ").indexOf(kind) >= 0;
        o.hidden = !ok;
        o.disabled = !ok;
        if (ok && first === null) first = o;
      });
      if (!current || current.disabled) select.value = first ? first.value : "";
    }
    function update() {
      var kind = source.value.split(":")[0];
      fit(injection, kind);
      fit(limit, kind);
      rad.hidden = limit.value !== "number";
    }
    source.addEventListener("change", update);
    limit.addEventListener("change", update);
    update();
  }

  function bindCopy() {
    document.querySelectorAll("button.copy[data-copy]").forEach(function (button) {
      button.addEventListener("click", function () {
        var text = button.getAttribute("data-copy");
        if (navigator.clipboard && navigator.clipboard.writeText) {
          navigator.clipboard.writeText(text).then(function () { button.textContent = "Copied"; });
        } else {
          var input = button.parentNode.querySelector("input.link");
          if (input) { input.select(); document.execCommand("copy"); button.textContent = "Copied"; }
        }
      });
    });
  }

  function pollJob(row) {
    var id = row.getAttribute("data-job");
    fetch("/admin/jobs/" + encodeURIComponent(id) + ".json", {
      credentials: "same-origin", headers: { "Accept": "application/json" }
    }).then(function (r) {
      if (!r.ok) throw new Error("HTTP " + r.status);
      return r.json();
    }).then(function (job) {
      row.querySelector(".state").textContent = job.state;
      row.querySelector(".stage").textContent = job.stage || "";
      row.querySelector("progress.fraction").value = job.fraction || 0;
      row.querySelector(".pct").textContent = Math.round((job.fraction || 0) * 100) + "%";
      row.querySelector(".err").textContent = (job.error || "").slice(0, 200);
      row.setAttribute("data-state", job.state);
      if (job.state === "queued" || job.state === "running") {
        window.setTimeout(function () { pollJob(row); }, 2000);
      } else if (job.state === "done") {
        window.location.reload();
      }
    }).catch(function () {
      window.setTimeout(function () { pollJob(row); }, 5000);
    });
  }

  function bindJobs() {
    document.querySelectorAll("tr.job").forEach(function (row) {
      var state = row.getAttribute("data-state");
      if (state === "queued" || state === "running") pollJob(row);
    });
  }

  // Results pages follow the data as it arrives: a reload every N s while the box is ticked
  // and the tab is visible (the numbers are computed server-side, so a reload is the update).
  function bindLive() {
    var box = document.getElementById("live");
    if (!box) return;
    var seconds = parseInt(box.getAttribute("data-interval-s"), 10) || 30;
    window.setInterval(function () {
      if (box.checked && document.visibilityState === "visible") window.location.reload();
    }, seconds * 1000);
  }

  document.addEventListener("DOMContentLoaded", function () {
    bindCopy();
    bindJobs();
    bindLive();
    bindPrecomputeForm();
  });
})();
