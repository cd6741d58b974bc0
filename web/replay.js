// The replay page: plays a stored episode (its stored poses, drawn by the server in the 3-D
// view) and follows it on the minimap. /ws/replay/<id> sends the episode, then one frame
// per step; "Watch again" asks for another pass.
"use strict";

const OUTCOME_TEXT = { arrived: "reached the goal", collided: "crashed", timeout: "ran out of time", aborted: "stopped" };
const $ = (id) => document.getElementById(id);
const replay = { summary: null, frames: [], ended: false, error: null };
window.navcoach = replay; // read by the browser tests

function text(id, value) {
  $(id).textContent = value;
}

function onMessage(event) {
  const message = JSON.parse(event.data);
  if (message.type === "replay") {
    replay.summary = message;
    const episode = message.episode;
    const who = episode.player_name || "the AI";
    text("replay-player", episode.source === "scripted" ? `${who} (scripted bot)` : who);
    text("replay-world", episode.world);
    text("replay-final", `${episode.return.toFixed(1)} in ${episode.steps} steps`);
    text("hud-notice", `Watching ${who}'s best drive: it ${OUTCOME_TEXT[episode.outcome] || episode.outcome}.`);
    $("play-world").href = `/game?world=${encodeURIComponent(episode.world)}`;
    $("view").src = message.view;
  } else if (message.type === "frame") {
    replay.frames.push(message);
    text("replay-step", `${message.index + 1} / ${replay.summary.frames}`);
    text("replay-return", message.return.toFixed(1));
    Wayfinding.drawMinimap($("minimap"), replay.summary.scene, { pose: message.pose, goal: replay.summary.goal });
  } else if (message.type === "replay_end") {
    replay.ended = true;
    $("again").disabled = false;
  } else if (message.type === "error") {
    replay.error = message;
    text("hud-notice", message.message);
  }
}

function connect() {
  const episode = new URLSearchParams(location.search).get("episode");
  if (!/^\d+$/.test(episode || "")) {
    text("hud-notice", "No episode to replay: pick one on the leaderboard.");
    return;
  }
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  const socket = new WebSocket(`${scheme}//${location.host}/ws/replay/${episode}`);
  socket.addEventListener("message", onMessage);
  $("again").addEventListener("click", () => {
    replay.frames = [];
    replay.ended = false;
    $("again").disabled = true;
    socket.send(JSON.stringify({ type: "again" }));
  });
}

text("hud-hint", Wayfinding.webglHint());
connect();
