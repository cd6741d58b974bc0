// Landing page: choose (or recall) a display name, pick a world, go to the game page.
// The player token lives in localStorage; names are only ever inserted as text.
"use strict";

const TOKEN_KEY = "navcoach.token";
const $ = (id) => document.getElementById(id);

function showError(message) {
  $("error").textContent = message || "";
}

function showPlayer(name) {
  $("player-name").textContent = name;
  $("welcome").hidden = false;
  $("name-form").hidden = true;
  $("pick").hidden = false;
}

function askName() {
  $("welcome").hidden = true;
  $("name-form").hidden = false;
  $("pick").hidden = true;
  $("name").focus();
}

async function recallPlayer() {
  const token = localStorage.getItem(TOKEN_KEY);
  if (!token) return askName();
  const response = await fetch("/api/players/me", { headers: { "X-Player-Token": token } });
  if (!response.ok) {
    localStorage.removeItem(TOKEN_KEY);
    return askName();
  }
  showPlayer((await response.json()).name);
}

async function saveName(event) {
  event.preventDefault();
  showError("");
  const response = await fetch("/api/players", {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify({ name: $("name").value }),
  });
  const body = await response.json();
  if (!response.ok) return showError(body.detail || "could not save the name");
  localStorage.setItem(TOKEN_KEY, body.token);
  showPlayer(body.name);
}

async function loadWorlds() {
  const { worlds } = await (await fetch("/api/worlds")).json();
  for (const name of worlds) {
    const option = document.createElement("option");
    option.value = name;
    option.textContent = name;
    $("world").append(option);
  }
}

$("name-form").addEventListener("submit", saveName);
$("change-name").addEventListener("click", () => {
  localStorage.removeItem(TOKEN_KEY);
  askName();
});
$("play").addEventListener("click", () => {
  location.href = "/game?world=" + encodeURIComponent($("world").value);
});
loadWorlds().catch(() => showError("cannot reach the server"));
recallPlayer().catch(() => showError("cannot reach the server"));
