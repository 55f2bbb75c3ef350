// LocAR field dashboard: top-down view per floor in the chosen display's VIO frame (x right, z down
// the page, so the view is seen from above with +y toward the viewer), estimates with their 1-sigma
// ring, ground truth (hollow squares) once the display has checked in, link quality and round status.
"use strict";

const PX_PER_M = 14;
const params = new URLSearchParams(location.search);
let display = params.get("display") || "";
let source = null;

function el(tag, attrs = {}, text = "") {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text) e.textContent = text;
  return e;
}

function drawFloor(floor, items, gt, state) {
  const all = items.concat(gt);
  const xs = all.map(p => p.x), zs = all.map(p => p.z);
  const minX = Math.min(...xs) - 4, maxX = Math.max(...xs) + 4;
  const minZ = Math.min(...zs) - 4, maxZ = Math.max(...zs) + 4;
  const w = Math.max(240, (maxX - minX) * PX_PER_M), h = Math.max(200, (maxZ - minZ) * PX_PER_M);
  const box = el("div", { class: "floor", "data-floor": String(floor) });
  box.appendChild(el("h2", {}, `floor ${floor} (${(floor * state.floor_height_m).toFixed(0)} m)`));
  const canvas = el("canvas", { width: String(Math.round(w)), height: String(Math.round(h)) });
  box.appendChild(canvas);
  const ctx = canvas.getContext("2d");
  const X = x => (x - minX) * PX_PER_M, Z = z => (z - minZ) * PX_PER_M;
  ctx.strokeStyle = "#262626";
  for (let gx = Math.ceil(minX); gx <= maxX; gx++) { ctx.beginPath(); ctx.moveTo(X(gx), 0); ctx.lineTo(X(gx), h); ctx.stroke(); }
  for (let gz = Math.ceil(minZ); gz <= maxZ; gz++) { ctx.beginPath(); ctx.moveTo(0, Z(gz)); ctx.lineTo(w, Z(gz)); ctx.stroke(); }
  for (const g of gt) {
    ctx.strokeStyle = "#bbb"; ctx.lineWidth = 2;
    ctx.strokeRect(X(g.x) - 6, Z(g.z) - 6, 12, 12);
    ctx.fillStyle = "#bbb"; ctx.font = "11px sans-serif"; ctx.fillText(g.id + " (truth)", X(g.x) + 8, Z(g.z) + 14);
  }
  for (const p of items) {
    const x = X(p.x), z = Z(p.z);
    if (!p.is_display && p.sigma_m) {
      ctx.beginPath(); ctx.arc(x, z, Math.max(4, p.sigma_m * PX_PER_M), 0, 2 * Math.PI);
      ctx.strokeStyle = p.converged ? "#3c3" : "#f90"; ctx.lineWidth = 1.5; ctx.stroke();
    }
    ctx.beginPath(); ctx.arc(x, z, p.is_display ? 7 : 5, 0, 2 * Math.PI);
    ctx.fillStyle = p.is_display ? "#39f" : (p.converged ? "#3c3" : "#f90"); ctx.fill();
    ctx.fillStyle = "#eee"; ctx.font = "12px sans-serif";
    ctx.fillText(p.id + (p.is_display ? " (display)" : ""), x + 9, z - 6);
  }
  canvas.dataset.users = items.map(p => p.id).join(",");
  return box;
}

function render(state) {
  document.getElementById("team").textContent = state.team;
  const select = document.getElementById("display");
  const options = state.displays.join(",");
  if (select.dataset.options !== options) {
    select.innerHTML = "";
    for (const d of state.displays) select.appendChild(el("option", { value: d }, d));
    select.dataset.options = options;
  }
  if (state.display) select.value = state.display;

  const floors = document.getElementById("floors");
  floors.innerHTML = "";
  const byFloor = new Map();
  for (const p of state.positions) { if (!byFloor.has(p.floor)) byFloor.set(p.floor, []); byFloor.get(p.floor).push(p); }
  const gtByFloor = new Map();
  for (const g of state.groundtruth) { if (!gtByFloor.has(g.floor)) gtByFloor.set(g.floor, []); gtByFloor.get(g.floor).push(g); }
  const floorIds = [...new Set([...byFloor.keys(), ...gtByFloor.keys()])].sort((a, b) => b - a);
  for (const f of floorIds) floors.appendChild(drawFloor(f, byFloor.get(f) || [], gtByFloor.get(f) || [], state));
  floors.dataset.positions = state.positions.map(p => `${p.id}@${p.x.toFixed(2)},${p.z.toFixed(2)}`).join(";");

  const tbody = document.querySelector("#nodes tbody");
  tbody.innerHTML = "";
  for (const n of state.nodes) {
    const tr = el("tr", { "data-node": n.id });
    const age = n.last_vio_age_s;
    const cls = n.online === false ? "offline" : (age === null || age > 2 ? "stale" : "ok");
    tr.appendChild(el("td", { class: cls }, n.id));
    tr.appendChild(el("td", {}, n.kind));
    tr.appendChild(el("td", {}, n.vio_hz.toFixed(1)));
    tr.appendChild(el("td", {}, n.range_hz.toFixed(1)));
    tr.appendChild(el("td", {}, age === null ? "—" : `${age.toFixed(1)} s ago`));
    tbody.appendChild(tr);
  }

  const round = document.getElementById("round");
  if (state.round) {
    const r = state.round;
    const done = r.nodes.filter(n => n.status === "accepted").length;
    round.textContent = `round ${r.round_id}: ${r.state} — ${done}/${r.nodes.length} checked in — ${r.instruction}`;
    round.dataset.state = r.state;
  } else {
    round.textContent = "no check-in round";
  }

  // messages not shown: stamped far ahead of the team clock (a device's clock off), invalid, or naming
  // more nodes than the dashboard holds (ids invented on the broker)
  const dropped = state.dropped || {}, parts = [];
  if (dropped.clock_jumps) parts.push(`${dropped.clock_jumps} stamped far ahead of the team clock`);
  if (dropped.invalid) parts.push(`${dropped.invalid} invalid`);
  if (dropped.node_limit) parts.push(`${dropped.node_limit} naming nodes beyond the table's limit`);
  document.getElementById("dropped").textContent = parts.length ? "dropped: " + parts.join(", ") : "";
}

function connect() {
  if (source) source.close();
  source = new EventSource("/events" + (display ? "?display=" + encodeURIComponent(display) : ""));
  source.addEventListener("state", ev => {
    document.getElementById("conn").textContent = "live";
    render(JSON.parse(ev.data));
  });
  source.onerror = () => { document.getElementById("conn").textContent = "reconnecting…"; };
}

document.getElementById("display").addEventListener("change", ev => {
  display = ev.target.value;
  history.replaceState(null, "", "?display=" + encodeURIComponent(display));
  connect();
});
connect();
