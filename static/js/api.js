// The public /api/v1 over fetch; every failure becomes an ApiError with a readable message.

export const API = "/api/v1";

export class ApiError extends Error {
  constructor(status, detail, code, fields = []) {
    super(detail);
    this.status = status;
    this.code = code;
    this.fields = fields;
  }
}

async function fail(response) {
  let body = null;
  try {
    body = await response.json();
  } catch {
    // not JSON (a proxy's error page): say what we got
  }
  const detail = body?.detail ?? `${response.status} ${response.statusText}`;
  return new ApiError(response.status, String(detail), body?.code ?? "http_error", body?.fields ?? []);
}

function offline(err) {
  return new ApiError(0, `Cannot reach the server (${err.message}). Check the network and try again.`,
    "connection_lost");
}

export async function api(path, { method = "GET", json, form } = {}) {
  const init = { method, headers: { accept: "application/json" } };
  if (json !== undefined) {
    init.body = JSON.stringify(json);
    init.headers["content-type"] = "application/json";
  } else if (form !== undefined) {
    init.body = form;
  }
  let response;
  try {
    response = await fetch(API + path, init);
  } catch (err) {
    throw offline(err);
  }
  if (!response.ok) throw await fail(response);
  return response.status === 204 ? null : response.json();
}

// A multipart upload with progress (fetch cannot report upload progress).
export function upload(path, form, onProgress) {
  return new Promise((resolve, reject) => {
    const xhr = new XMLHttpRequest();
    xhr.open("POST", API + path);
    xhr.setRequestHeader("accept", "application/json");
    xhr.upload.onprogress = (e) => e.lengthComputable && onProgress?.(e.loaded / e.total);
    xhr.onerror = () => reject(offline(new Error("upload interrupted")));
    xhr.onload = () => {
      let body = null;
      try {
        body = JSON.parse(xhr.responseText);
      } catch {
        // handled below
      }
      if (xhr.status >= 200 && xhr.status < 300) return resolve(body);
      reject(new ApiError(xhr.status, body?.detail ?? `${xhr.status} ${xhr.statusText}`,
        body?.code ?? "http_error", body?.fields ?? []));
    };
    xhr.send(form);
  });
}

export const qs = (params) => {
  const q = new URLSearchParams();
  for (const [k, v] of Object.entries(params)) if (v !== undefined && v !== null && v !== "") q.set(k, v);
  const s = q.toString();
  return s ? `?${s}` : "";
};
