// Shared by the pages: number formatting and fetching JSON.
"use strict";
const fmt = (v, digits = 3, scale = 1) =>
  v === null || v === undefined || Number.isNaN(v) ? "n/a" : (v * scale).toFixed(digits);
const mrad = (v) => fmt(v, 3, 1e3) + " mrad";
async function getJSON(url) {
  const r = await fetch(url, { cache: "no-store" });
  if (!r.ok) throw new Error(url + ": " + r.status);
  return r.json();
}
function el(tag, attrs = {}, text = "") {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== "") e.textContent = text;
  return e;
}
