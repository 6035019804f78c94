// strapcal operator panel: follows the station's runs over server-sent events
// (/api/panel/events), starts runs, answers operator prompts and aborts runs.
// No framework, no build step; the DOM is built with textContent only (no HTML strings).
// Part of strapcal, MIT OR Apache-2.0.
"use strict";

(function () {
  const runsBox = document.getElementById("runs");
  const streamState = document.getElementById("stream-state");
  const form = document.getElementById("start");
  const canOperate = runsBox && runsBox.dataset.canOperate === "yes";
  const csrf = form ? form.dataset.csrf : "";
  const cards = new Map();
  // Milliseconds from a batch of samples reaching the station to its figures on this page
  // (the station stamps `sample_unix_ms`; same clock when browser and station share a host).
  window.strapcalLatencyMs = [];
  const lastSample = new Map();

  function el(tag, attrs, text) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (v !== undefined && v !== null) e.setAttribute(k, v);
    }
    if (text !== undefined && text !== null) e.textContent = text;
    return e;
  }

  function localTime(ms) {
    if (!ms) return "";
    return new Date(ms).toLocaleString(undefined, { timeZoneName: "short" });
  }

  function duration(s) {
    if (s === null || s === undefined || !isFinite(s)) return "—";
    s = Math.max(0, Math.round(s));
    const m = Math.floor(s / 60);
    return m > 0 ? m + " min " + (s % 60) + " s" : s + " s";
  }

  async function post(url, body) {
    const response = await fetch(url, {
      method: "POST",
      headers: { "Content-Type": "application/json", "X-CSRF-Token": csrf },
      body: JSON.stringify(body),
      credentials: "same-origin",
    });
    const data = await response.json().catch(() => ({}));
    if (!response.ok) throw new Error(data.error || response.status + " " + response.statusText);
    return data;
  }

  function card(run) {
    let c = cards.get(run.id);
    if (c) return c;
    const root = el("article", { class: "live-card", id: "run-" + run.id, "aria-labelledby": "run-" + run.id + "-h" });
    const h = el("h3", { id: "run-" + run.id + "-h" });
    const state = el("span", { class: "status", "data-field": "state" });
    const title = el("span", { "data-field": "title" });
    h.append(state, " ", title);
    const meta = el("p", { class: "meta", "data-field": "meta" });
    const progress = el("progress", { max: "1", value: "0", "aria-label": "step progress" });
    const facts = el("dl", { class: "facts" });
    const fields = {};
    for (const [key, label] of [["step", "Step"], ["samples", "Samples"], ["elapsed", "Elapsed"], ["eta", "Step ETA"], ["run", "Stored run"], ["message", "Result"]]) {
      facts.append(el("dt", {}, label));
      fields[key] = el("dd", { "data-field": key });
      facts.append(fields[key]);
    }
    const channels = el("table", { class: "live-channels" });
    channels.append(el("caption", {}, "Latest means and noise of this step (volts)"));
    const thead = el("thead");
    const tr = el("tr");
    for (const t of ["channel", "mean / V", "sd / V", "n"]) tr.append(el("th", { scope: "col" }, t));
    thead.append(tr);
    const tbody = el("tbody");
    channels.append(thead, tbody);
    const prompt = el("div", { class: "prompt", "data-field": "prompt", hidden: "" });
    const events = el("ol", { class: "events", "aria-label": "events" });
    const actions = el("p", { class: "actions" });
    let abort = null;
    if (canOperate) {
      abort = el("button", { type: "button", class: "abort", "data-action": "abort" }, "Abort run");
      abort.addEventListener("click", async () => {
        if (!window.confirm("Abort this calibration? Nothing of it becomes current.")) return;
        abort.disabled = true;
        try { await post("/api/panel/runs/" + run.id + "/abort", {}); }
        catch (e) { fields.message.textContent = "abort refused: " + e.message; abort.disabled = false; }
      });
      actions.append(abort);
    }
    root.append(h, meta, progress, facts, prompt, channels, events, actions);
    runsBox.prepend(root);
    c = { root, state, title, meta, progress, fields, tbody, prompt, events, abort, promptSeq: null, eventCount: -1 };
    cards.set(run.id, c);
    return c;
  }

  function renderPrompt(c, run) {
    const p = run.prompt;
    const seq = p ? p.seq : null;
    if (seq === c.promptSeq) return;
    c.promptSeq = seq;
    c.prompt.replaceChildren();
    if (!p) { c.prompt.hidden = true; return; }
    c.prompt.hidden = false;
    c.prompt.setAttribute("role", "group");
    c.prompt.setAttribute("aria-label", "operator prompt");
    c.prompt.append(el("p", { class: "instruction", "data-field": "instruction" }, p.instruction));
    if (p.kind === "position") {
      c.prompt.append(el("img", {
        src: "/panel/runs/" + run.id + "/prompt/" + p.seq + ".svg",
        alt: "The block with " + p.condition.replace(/^the block rests with /, "") + ", body axes and the local vertical",
        width: "320", height: "330",
      }));
    } else if (p.rate) {
      c.prompt.append(el("p", { class: "rate" }, "Table: " + p.rate[1].toFixed(3) + " °/s about block " + p.rate[0]));
    }
    c.prompt.append(el("p", { class: "condition" }, "Confirm when " + p.condition + "."));
    if (!canOperate) {
      c.prompt.append(el("p", { class: "meta" }, "Answering needs the role operator."));
      return;
    }
    const buttons = el("p", { class: "answers" });
    for (const [answer, label] of [["continue", "Continue"], ["repeat", "Repeat"], ["abort", "Abort"]]) {
      const b = el("button", { type: "button", "data-answer": answer }, label);
      b.addEventListener("click", async () => {
        for (const x of buttons.querySelectorAll("button")) x.disabled = true;
        try { await post("/api/panel/runs/" + run.id + "/answer", { prompt: p.seq, answer }); }
        catch (e) {
          buttons.append(el("span", { role: "alert" }, " " + e.message));
          for (const x of buttons.querySelectorAll("button")) x.disabled = false;
        }
      });
      buttons.append(b);
    }
    c.prompt.append(buttons);
    // Keyboard: Enter on the focused Continue answers, unless the operator is elsewhere.
    const active = document.activeElement;
    if (!active || active === document.body || (active.dataset && active.dataset.answer)) {
      buttons.querySelector("button").focus();
    }
  }

  function render(run, now) {
    const c = card(run);
    c.root.dataset.state = run.state;
    c.state.textContent = run.state;
    c.state.className = "status status-" + (run.state === "starting" ? "running" : run.state);
    c.title.textContent = (run.serial || run.expected_serial || "?") + " · " + run.procedure + " on " + run.board;
    c.meta.textContent = "started " + localTime(run.started_unix_ms) + " by " + run.started_by +
      " · rig " + run.rig + " · configuration " + run.config +
      (run.ended_unix_ms ? " · ended " + localTime(run.ended_unix_ms) : "");
    const f = c.fields;
    f.step.textContent = run.step ? run.step + " (step " + run.steps_begun + ")" : "—";
    f.samples.textContent = run.step_total ? run.step_samples + " / " + run.step_total : "—";
    c.progress.max = run.step_total || 1;
    c.progress.value = run.step_samples || 0;
    const end = run.ended_unix_ms || now;
    f.elapsed.textContent = duration((end - run.started_unix_ms) / 1000);
    f.eta.textContent = run.state === "running" ? duration(run.step_eta_s) : "—";
    f.run.replaceChildren();
    if (run.run_id) {
      f.run.append(el("a", { href: "/runs/" + run.run_id }, "#" + run.run_id));
      if (run.serial) {
        f.run.append(" · ", el("a", { href: "/devices/" + encodeURIComponent(run.serial) }, run.serial));
      }
    } else {
      f.run.textContent = "—";
    }
    f.message.textContent = run.message || "";
    c.tbody.replaceChildren();
    for (const ch of run.channels) {
      const tr = el("tr");
      tr.append(el("th", { scope: "row" }, ch.name), el("td", { class: "num" }, ch.mean_v.toExponential(6)),
        el("td", { class: "num" }, ch.sd_v.toExponential(3)), el("td", { class: "num" }, String(ch.n)));
      c.tbody.append(tr);
    }
    if (run.event_count !== c.eventCount) {
      c.eventCount = run.event_count;
      c.events.replaceChildren();
      for (const e of run.events.slice(-10)) {
        const li = el("li", { class: "event event-" + e.kind });
        li.append(el("time", { datetime: e.at }, localTime(Date.parse(e.at))), " ", el("b", {}, e.kind), " " + e.step + ": " + e.message);
        c.events.append(li);
      }
    }
    renderPrompt(c, run);
    if (c.abort) c.abort.hidden = run.state !== "running" && run.state !== "starting";
    // Only a batch newer than one this page has already shown is timed: the first snapshot
    // after a (re)load carries the last batch of a run that may be waiting at a prompt.
    if (run.sample_unix_ms && lastSample.get(run.id) !== run.sample_unix_ms) {
      if (lastSample.has(run.id)) window.strapcalLatencyMs.push(Date.now() - run.sample_unix_ms);
      lastSample.set(run.id, run.sample_unix_ms);
    }
  }

  // Elapsed time of running runs goes on between snapshots.
  let latest = null;
  setInterval(() => { if (latest) for (const run of latest.runs) {
    const c = cards.get(run.id);
    if (c && !run.ended_unix_ms) c.fields.elapsed.textContent = duration((Date.now() - run.started_unix_ms) / 1000);
  } }, 1000);

  function apply(snapshot) {
    latest = snapshot;
    const now = Date.now();
    const seen = new Set();
    for (const run of snapshot.runs) { seen.add(run.id); render(run, now); }
    for (const [id, c] of cards) { if (!seen.has(id)) { c.root.remove(); cards.delete(id); } }
    if (snapshot.runs.length === 0) {
      streamState.textContent = "Connected · no run started from this station's panel yet.";
    } else {
      streamState.textContent = "Connected · " + snapshot.runs.length + " run(s) · times in your local zone.";
    }
  }

  if (runsBox) {
    const source = new EventSource("/api/panel/events");
    source.addEventListener("snapshot", (e) => {
      try { apply(JSON.parse(e.data)); }
      catch (err) { streamState.textContent = "Cannot show the station's state: " + err; }
    });
    source.addEventListener("error", () => {
      streamState.textContent = "Connection to the station lost; reconnecting…";
    });
  }

  if (form) {
    const board = document.getElementById("board");
    const other = document.getElementById("board-other");
    const result = document.getElementById("start-result");
    const syncOther = () => { other.parentElement.hidden = board.value !== "other"; };
    board.addEventListener("change", syncOther);
    syncOther();
    form.addEventListener("submit", async (e) => {
      e.preventDefault();
      const button = document.getElementById("start-button");
      button.disabled = true;
      result.textContent = "Starting…";
      try {
        const data = await post("/api/panel/runs", {
          board: board.value === "other" ? other.value.trim() : board.value,
          procedure: document.getElementById("procedure").value,
          config: document.getElementById("config").value,
          rig: document.getElementById("rig").value,
          serial: document.getElementById("serial").value.trim(),
          realtime: document.getElementById("realtime").checked,
        });
        result.textContent = "Started (live run " + data.id + ").";
      } catch (err) {
        result.textContent = "Not started: " + err.message;
      } finally {
        button.disabled = false;
      }
    });
  }
})();
