// Messages nobody can miss: errors stay until dismissed, the connection state is always shown.

const box = () => document.getElementById("messages");

export function showError(err, context = "") {
  const text = (context ? `${context}: ` : "") + (err?.message ?? String(err));
  return show(text, "fail");
}

export function showInfo(text) {
  return show(text, "info", 6000);
}

function show(text, kind, timeout = 0) {
  const msg = document.createElement("div");
  msg.className = `banner ${kind} message`;
  msg.setAttribute("role", kind === "fail" ? "alert" : "status");
  const span = document.createElement("span");
  span.className = "text";
  span.textContent = text;
  const close = document.createElement("button");
  close.className = "secondary";
  close.textContent = "Dismiss";
  close.addEventListener("click", () => msg.remove());
  msg.append(span, close);
  box().append(msg);
  if (timeout) setTimeout(() => msg.remove(), timeout);
  return msg;
}

export function clearMessages() {
  box().replaceChildren();
}

export function setConnection(state) {
  const el = document.getElementById("connection");
  const text = { live: "● live", polling: "● live (polling)", lost: "Connection lost — retrying…", idle: "" }[state];
  el.textContent = text ?? "";
  el.classList.toggle("lost", state === "lost");
}
