(async function () {
  const D = JSON.parse(document.getElementById("jointshield-data").textContent);
  const viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
  window.viewer = viewer;
  const query = (location.hash || "").replace(/^#/, "") || (location.search || "").replace(/^\?/, "");
  const opts = new URLSearchParams(query);
  function b64(id) {
    const s = document.getElementById(id).textContent.trim();
    const bin = atob(s);
    const out = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out;
  }
  async function unpack(bytes) {
    if (!D.compressed || bytes.length === 0) return bytes;
    const ds = new DecompressionStream("gzip");
    const buf = await new Response(new Blob([bytes]).stream().pipeThrough(ds)).arrayBuffer();
    return new Uint8Array(buf);
  }
  const scene = await unpack(b64("jointshield-scene"));
  const dv = new DataView(scene.buffer, scene.byteOffset, scene.byteLength);
  for (let off = 0; off < scene.length;) {
    const n = dv.getUint32(off, true);
    viewer.handle_command_bytearray(scene.slice(off + 4, off + 4 + n));
    off += 4 + n;
  }
  for (const [src, dst] of D.clones) {
    const s = viewer.scene_tree.find(src.concat(["<object>"])).object;
    if (s && s.children.length + (s.geometry ? 1 : 0) > 0) {
      viewer.scene_tree.find(dst.concat(["<object>"])).set_object(s.clone());
    }
  }
  const anim = await unpack(b64("jointshield-animation"));
  if (anim.length > 0) viewer.handle_command_bytearray(anim);
  if (viewer.gui && viewer.gui.close) viewer.gui.close();
  // camera: meshcat's world is z-up, three.js's y-up (x, y, z) -> (x, z, -y)
  const cp = D.camera.position, ct = D.camera.target;
  viewer.camera.position.set(cp[0], cp[2], -cp[1]);
  viewer.controls.target.set(ct[0], ct[2], -ct[1]);
  viewer.controls.update();

  const THREE = MeshCat.THREE;
  const colors = opts.get("colors") !== "0";
  const overlay = opts.get("overlay") !== "0";
  if (opts.get("hide") === "1") {
    viewer.scene_tree.find(["meshcat", "jointshield"]).set_property("visible", false);
  }
  // per geometry: its meshes with their own materials and original colours
  const geoms = [];
  for (const r of D.robots) {
    for (const g of r.geoms) {
      if (!g.states) continue;
      const node = viewer.scene_tree.find(g.path);
      const mats = [];
      node.object.traverse((o) => {
        if (!o.material) return;
        const own = Array.isArray(o.material) ? o.material.map((m) => m.clone()) : o.material.clone();
        o.material = own;
        for (const m of (Array.isArray(own) ? own : [own])) if (m.color) mats.push([m, m.color.clone()]);
      });
      geoms.push({ states: g.states, mats: mats, shown: "0" });
    }
  }
  const band = new THREE.Color(D.band_color[0], D.band_color[1], D.band_color[2]);
  const limit = new THREE.Color(D.limit_color[0], D.limit_color[1], D.limit_color[2]);
  // overlays
  const labels = [];
  let info = null;
  if (overlay) {
    for (const r of D.robots) {
      const el = document.createElement("div");
      el.className = "js-label";
      const mm = r.min_margin === null ? "" : "<small>min margin " + r.min_margin.toFixed(3) + " rad</small>";
      el.innerHTML = "";
      el.appendChild(document.createTextNode(r.label));
      el.insertAdjacentHTML("beforeend", mm);
      document.body.appendChild(el);
      const p = new THREE.Vector3(r.anchor[0], r.anchor[1], r.anchor[2]);
      viewer.scene.updateMatrixWorld();
      labels.push([el, p.applyMatrix4(viewer.scene.matrixWorld)]);
    }
    info = document.createElement("div");
    info.id = "js-info";
    document.body.appendChild(info);
  }
  function sw(c) {
    return '<span class="js-swatch" style="background:#' + c.getHexString() + '"></span>';
  }
  const legend = sw(band) + "in barrier band" + sw(limit) + "past limit";
  function currentTime() {
    const acts = viewer.animator.actions;
    if (!acts.length) return 0;
    return acts.reduce((a, x) => Math.max(a, x.time), 0);
  }
  function tick() {
    const t = currentTime();
    const k = Math.max(0, Math.min(D.frames - 1, Math.round(t * D.fps)));
    let dirty = false;
    for (const g of geoms) {
      const s = colors ? g.states[k] : "0";
      if (s === g.shown) continue;
      for (const [m, c0] of g.mats) m.color.copy(s === "2" ? limit : s === "1" ? band : c0);
      g.shown = s;
      dirty = true;
    }
    if (overlay) {
      const w = viewer.dom_element.clientWidth, h = viewer.dom_element.clientHeight;
      viewer.camera.updateMatrixWorld();
      for (const [el, p] of labels) {
        const v = p.clone().project(viewer.camera);
        el.style.left = ((v.x + 1) / 2 * w).toFixed(1) + "px";
        el.style.top = ((1 - v.y) / 2 * h).toFixed(1) + "px";
        el.style.display = v.z < 1 ? "block" : "none";
      }
      info.innerHTML = D.robot + " &middot; t = " + t.toFixed(2) + " s / " + D.duration.toFixed(2) + " s" + legend;
    }
    if (dirty) viewer.set_dirty();
    requestAnimationFrame(tick);
  }
  if (opts.has("t")) {
    viewer.animator.pause();
    viewer.animator.seek(parseFloat(opts.get("t")) || 0);
  } else if (opts.get("play") === "0") {
    viewer.animator.pause();
    viewer.animator.seek(0);
  }
  tick();
  viewer.set_dirty();
  document.body.dataset.ready = "1";
})().catch((err) => {
  document.body.dataset.ready = "error";
  document.body.insertAdjacentText("afterbegin", "jointshield: could not load the scene: " + err);
  throw err;
});
