// The operator page: polls /api/state, draws it, and sends the buttons' commands.
"use strict";
const $ = (id) => document.getElementById(id);
const NS = "http://www.w3.org/2000/svg";
let lastFrameSeq = null;
let lastThumbs = "";

function el(tag, attrs, parent) {
  const e = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}

async function send(command, id) {
  const body = { command };
  if (id !== undefined) body.id = id;
  const r = await fetch("/api/command", { method: "POST", body: JSON.stringify(body) });
  const j = await r.json();
  $("reply").textContent = `${command}: ${j.accepted ? "accepted" : "refused"} — ${j.reason}`;
  return j;
}

function drawOverlay(o) {
  const svg = $("overlay");
  svg.replaceChildren();
  if (!o) return;
  for (const b of o.boxes) {
    el("polygon", { points: b.map((p) => p.join(",")).join(" "), fill: "none", stroke: "#59bfff", "stroke-width": 2 }, svg);
  }
  if (o.jaw) {
    el("line", { x1: o.jaw[0][0], y1: o.jaw[0][1], x2: o.jaw[1][0], y2: o.jaw[1][1], stroke: "#1ad933", "stroke-width": 3 }, svg);
  }
  if (o.mid) el("circle", { cx: o.mid[0], cy: o.mid[1], r: 5, fill: "#ff66bf" }, svg);
}

function drawTray(svg, size, boxes, label, thumbs) {
  const s = 600;
  const [w, h] = size;
  svg.setAttribute("viewBox", `0 0 ${w * s} ${h * s}`);
  svg.setAttribute("width", 260);
  svg.setAttribute("height", (260 * h) / w);
  svg.replaceChildren();
  for (const b of boxes) {
    if (!b.slot_m) continue;
    const [x, y, bw, bh] = b.slot_m;
    // tray y up, SVG y down
    el("rect", { x: x * s, y: (h - y - bh) * s, width: bw * s, height: bh * s, fill: "#c8e6c9", stroke: "#2e7d32" }, svg);
    if (thumbs && b.thumbnail) {
      const img = el("image", { href: `/api/thumb/${b.id}.png`, x: x * s, y: (h - y - bh) * s, width: bw * s,
        height: bh * s, preserveAspectRatio: "xMidYMid meet", style: "cursor: pointer" }, svg);
      img.addEventListener("click", () => send("unpack", b.id));
      el("title", {}, img).textContent = `hand over object ${b.id} next`;
    }
    const t = el("text", { x: (x + bw / 2) * s, y: (h - y - bh / 2) * s, "text-anchor": "middle", "font-size": 12 }, svg);
    t.textContent = label(b);
  }
}

function drawTimeline(tl) {
  const svg = $("timeline");
  svg.replaceChildren();
  if (tl.length === 0) return;
  const t0 = tl[0][0];
  const t1 = Math.max(tl[tl.length - 1][0], t0 + 1);
  const colour = (s) => (s.startsWith("unpack") || s.includes("handover") || s === "let_go" ? "#ffb74d"
    : s === "paused" || s === "faulted" || s === "stopping" ? "#e57373"
    : s.includes("plan") || s === "look" ? "#90caf9" : "#a5d6a7");
  tl.forEach(([t, s], i) => {
    const next = i + 1 < tl.length ? tl[i + 1][0] : t1;
    const x = ((t - t0) / (t1 - t0)) * 600;
    const w = Math.max(((next - t) / (t1 - t0)) * 600, 0.5);
    const r = el("rect", { x, y: 5, width: w, height: 30, fill: colour(s) }, svg);
    el("title", {}, r).textContent = `${s} at ${t.toFixed(1)} s`;
  });
  const end = el("text", { x: 598, y: 52, "text-anchor": "end", "font-size": 11 }, svg);
  end.textContent = `${(t1 - t0).toFixed(1)} s`;
}

async function refresh() {
  let st;
  try {
    st = await (await fetch("/api/state")).json();
  } catch (e) {
    $("state").textContent = "no supervisor";
    return;
  }
  const s = st.status;
  $("remote").style.display = st.remote ? "" : "none";
  for (const b of document.querySelectorAll("#buttons button")) {
    b.style.display = st.commands.includes(b.dataset.cmd) ? "" : "none";
  }
  if (s) {
    $("state").textContent = s.state;
    document.body.dataset.state = s.state;
    $("paused").style.display = s.paused ? "" : "none";
    document.body.dataset.paused = s.paused;
    $("phase").textContent = s.phase;
    const c = s.counts;
    $("counts").innerHTML =
      `<tr><td>seen</td><td>${c.seen}</td><td>grasped</td><td>${c.grasped}</td></tr>` +
      `<tr><td>placed</td><td>${c.placed}</td><td>handed over</td><td>${c.handed_over}</td></tr>` +
      `<tr><td>failed</td><td colspan="3">${Object.entries(c.failed).map(([k, n]) => `${k} ${n}`).join(", ") || "none"}</td></tr>`;
    $("error").textContent = s.last_error ? `last error: ${s.last_error}` : "";
  }
  if (st.frame && st.frame.seq !== lastFrameSeq) {
    lastFrameSeq = st.frame.seq;
    $("frame").src = `/api/frame.png?seq=${st.frame.seq}`;
  }
  drawOverlay(st.overlay);
  drawTray($("tray-planned"), st.tray.size_m, st.tray.planned, (b) => `#${b.object}`);
  drawTray($("tray-placed"), st.tray.size_m, st.tray.placed, (b) => `id ${b.id}`, true);
  const key = JSON.stringify(st.tray.placed.map((b) => b.id));
  if (key !== lastThumbs) {
    lastThumbs = key;
    const box = $("thumbs");
    box.replaceChildren();
    for (const b of st.tray.placed) {
      const btn = document.createElement("button");
      btn.id = `thumb-${b.id}`;
      btn.title = `hand over object ${b.id} next`;
      btn.onclick = () => send("unpack", b.id);
      if (b.thumbnail) {
        const img = document.createElement("img");
        img.src = `/api/thumb/${b.id}.png`;
        img.alt = `object ${b.id}`;
        btn.appendChild(img);
      }
      btn.appendChild(document.createTextNode(`id ${b.id}`));
      box.appendChild(btn);
    }
  }
  drawTimeline(st.timeline);
}

for (const b of document.querySelectorAll("#buttons button")) {
  b.onclick = () => send(b.dataset.cmd);
}
refresh();
setInterval(refresh, 500);
