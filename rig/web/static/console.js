// The console's pages: filled from the JSON API, kept live by the event stream (/api/events).
// Every button only asks the server; the server decides (and refuses what the state forbids).
"use strict";
const Leafweave = (() => {
  const $ = (id) => document.getElementById(id);
  const WORKING = ["calibrating", "scanning", "meshing", "foliating", "laying_out", "cutting", "paused"];
  let station = { interlocks: { known: false, reason: "not read yet" } };

  function text(el, value) { if (el.textContent !== value) el.textContent = value; }
  function ago(t) { return t ? new Date(t * 1000).toLocaleTimeString() : "-"; }

  async function post(url, body) {
    const r = await fetch(url, { method: "POST", headers: { "Content-Type": "application/json" },
                                 body: JSON.stringify(body || {}), credentials: "same-origin" });
    const data = await r.json().catch(() => ({}));
    if (!r.ok) throw new Error(`${r.status}: ${data.error || r.statusText}`);
    return data;
  }

  function showInterlocks(s) {
    station = s;
    const il = s.interlocks || {};
    const el = $("interlocks");
    if (!il.known) { el.innerHTML = `<span class="bad">interlocks: ${il.reason || "unknown"}</span>`; return; }
    const item = (name, ok, word) => `<span class="${ok ? "ok" : "bad"}" data-testid="interlock-${name}">${name}: ${word}</span>`;
    el.innerHTML = [item("lid", il.lid_closed, il.lid_closed ? "closed" : "OPEN"),
                    item("e-stop", il.estop_released, il.estop_released ? "released" : "PRESSED"),
                    item("air", true, il.air_assist ? "on" : "off"),
                    item("exhaust", true, il.exhaust ? "on" : "off"),
                    item("laser-enable", true, il.laser_enable ? "ON" : "off")].join(" · ");
  }
  const safe = () => !station.interlocks.known || station.interlocks.safe;

  function stream(query, handlers) {
    const source = new EventSource("/api/events" + query);
    for (const [name, fn] of Object.entries(handlers))
      source.addEventListener(name, (e) => fn(JSON.parse(e.data)));
    return source;
  }

  // --- the jobs page ----------------------------------------------------------------------
  function jobsPage() {
    const startButton = $("start");
    const refreshStart = () => { startButton.disabled = !safe(); };
    stream("", {
      station: (s) => { showInterlocks(s); refreshStart(); },
      jobs: (data) => {
        $("jobs").innerHTML = data.jobs.map((j) =>
          `<tr data-testid="job-row" data-job="${j.job}"><td><a href="/jobs/${encodeURIComponent(j.job)}">${j.job}</a></td>` +
          `<td data-testid="job-state" class="state-${j.state}">${j.state}</td><td>${j.stage || ""}</td>` +
          `<td>${ago(j.updated)}</td><td>${(j.object || "").split("/").pop()}</td></tr>`).join("");
      },
    });
    $("start-form").addEventListener("submit", async (e) => {
      e.preventDefault();
      text($("start-error"), "");
      try {
        const params = JSON.parse($("params").value || "{}");
        const made = await post("/api/jobs", { object: $("object").value, params });
        window.location.href = "/jobs/" + encodeURIComponent(made.id);
      } catch (err) { text($("start-error"), String(err.message || err)); }
    });
  }

  // --- the job page -----------------------------------------------------------------------
  function jobPage(jobId) {
    const base = "/api/jobs/" + encodeURIComponent(jobId);
    let status = null, live = null, toolpath = null, toolpathFor = null;

    function buttons() {
      if (!status) return;
      const st = status.state, owned = status.owner_pid !== null;
      const hasSheets = status.stages.some((s) => s.stage === "layout" && s.status === "done");
      $("pause").disabled = st !== "cutting";
      $("resume").disabled = !((st === "paused" && safe()) ||
                               (!owned && ["idle", "fault"].includes(st) && safe()));
      $("abort").disabled = !(owned || WORKING.includes(st));
      $("frame").disabled = !(hasSheets && !["cutting", "paused"].includes(st) && safe() && !station.framing &&
                              !(station.running || []).length);
    }

    async function loadToolpath() {
      const key = status.stages.find((s) => s.stage === "layout").finished;
      if (!key || toolpathFor === key) return;
      toolpathFor = key;
      const r = await fetch(base + "/sheets/1");
      toolpath = r.ok ? await r.json() : null;
      draw();
    }

    function draw() {
      const canvas = $("sheet"), ctx = canvas.getContext("2d");
      ctx.clearRect(0, 0, canvas.width, canvas.height);
      // the sheet's size as the job records it: "600x400" (mm), or [600, 400]
      const raw = (status && status.params.sheet) || "600x400";
      const size = Array.isArray(raw) ? raw : String(raw).split("x").map(Number);
      const k = Math.min(canvas.width / size[0], canvas.height / size[1]);
      const X = (x) => x * k, Y = (y) => canvas.height - y * k;  // G-code y grows upwards
      const cut = status && status.cut.length ? status.cut[0] : null;
      const done = cut ? (cut.done ? Infinity : cut.last_acked) : 0;
      if (toolpath) {
        for (const [line, x0, y0, x1, y1, burn] of toolpath.segments) {
          if (!burn) continue;
          ctx.strokeStyle = line <= done ? "#c0392b" : "#b5b5b5";
          ctx.lineWidth = line <= done ? 1.6 : 0.8;
          ctx.beginPath(); ctx.moveTo(X(x0), Y(y0)); ctx.lineTo(X(x1), Y(y1)); ctx.stroke();
        }
      }
      // the last status report is the laser's position only while it streams this job
      const pos = live && live.position;
      if (pos && status && ["cutting", "paused"].includes(status.state)) {
        ctx.fillStyle = "#0057d9";
        ctx.beginPath(); ctx.arc(X(pos.x), Y(pos.y), 5, 0, 2 * Math.PI); ctx.fill();
        text($("laser"), `laser: ${pos.state} at X ${pos.x.toFixed(1)} Y ${pos.y.toFixed(1)} mm`);
      } else {
        text($("laser"), "laser: not streaming this job");
      }
    }

    function showStatus(s) {
      status = s;
      const state = $("job-state");
      text(state, s.state); state.className = "state-" + s.state;
      text($("fault"), s.fault ? "fault: " + s.fault : "");
      $("stages").innerHTML = s.stages.map((g) =>
        `<tr data-stage="${g.stage}"><td>${g.stage}</td><td class="stage-status">${g.status}</td>` +
        `<td>${g.seconds == null ? "-" : g.seconds.toFixed(1)}</td><td>${g.artifacts}</td><td>${g.error || ""}</td></tr>`).join("");
      text($("cut-lines"), s.cut.length ? s.cut.map((c) =>
        `${c.file}: ${c.last_acked}/${c.lines} lines acknowledged${c.done ? " (done)" : ""}`).join("; ") : "no cut yet");
      showProgress();
      buttons();
      loadToolpath();
      draw();
    }

    function showProgress() {
      if (!status) return;
      const p = live && live.progress;
      let fraction = 0, words = status.state;
      const cut = status.cut.find((c) => !c.done);
      if (p) { fraction = p.fraction; words = `${p.stage}: ${Math.round(p.fraction * 100)}% ${p.message}`; }
      else if (status.state === "cutting" || status.state === "paused") {
        if (cut) { fraction = cut.last_acked / cut.lines; words = `cut ${cut.last_acked}/${cut.lines} lines`; }
      } else if (status.state === "done") { fraction = 1; words = "done"; }
      $("progress-bar").value = fraction;
      text($("progress"), words);
    }

    function showLive(l) {
      live = l;
      const have = new Set([...$("pictures").querySelectorAll("img")].map((i) => i.dataset.path));
      for (const pic of l.pictures) {
        if (have.has(pic.path)) continue;
        const fig = document.createElement("figure");
        fig.innerHTML = `<img data-testid="stage-picture" data-stage="${pic.stage}" data-path="${pic.path}"
          src="${base}/files/${pic.path}" alt="${pic.stage}: ${pic.path}"><figcaption>${pic.stage}: ${pic.path}</figcaption>`;
        $("pictures").appendChild(fig);
      }
      showProgress();
      draw();
    }

    for (const name of ["pause", "resume", "abort", "frame"]) {
      $(name).addEventListener("click", async () => {
        text($("action-error"), "");
        $(name).disabled = true;
        try { await post(`${base}/${name}`, name === "frame" ? { sheet: 1 } : {}); }
        catch (err) { text($("action-error"), String(err.message || err)); }
        buttons();
      });
    }
    stream("?job=" + encodeURIComponent(jobId), {
      station: (s) => { showInterlocks(s); buttons(); },
      job: showStatus,
      live: showLive,
    });
  }

  return { jobsPage, jobPage };
})();
