// The page's only way to the service: fetch and XMLHttpRequest against /v1, with
//  - the session: a token is asked for once (by the page's dialog) and exchanged for the
//    HttpOnly session cookie at POST /v1/session; a service without that route (GET
//    /v1/session is 404) gets the token as a bearer header, held in memory only;
//  - the CSRF header X-Terrex-CSRF on every request that writes;
//  - RFC 9457 problem details turned into ApiError with the service's `detail`.

const WRITE = new Set(["POST", "PUT", "PATCH", "DELETE"]);

export class ApiError extends Error {
  constructor(status, problem) {
    super(problem.detail || problem.title || `HTTP ${status}`);
    this.status = status;
    this.problem = problem;
  }
}

let bearer = null;
let askToken = async () => null;
let signedIn = () => {};
let pendingLogin = null;
let hasSessionRoute = null; // unknown until GET /v1/session answers

/** Set what is called after a sign-in, and the function that asks the user for a token:
 * (message) => Promise<string|null>. */
export function setTokenPrompt(onSignedIn, prompt) {
  signedIn = onSignedIn;
  askToken = prompt;
}

/** True when the token is held as a bearer header (a service without /v1/session). */
export function usesBearer() { return bearer !== null; }

function headersFor(method, extra) {
  const headers = new Headers(extra || {});
  if (WRITE.has(method)) headers.set("X-Terrex-CSRF", "1");
  if (bearer) headers.set("Authorization", `Bearer ${bearer}`);
  return headers;
}

function errorFrom(status, text, contentType) {
  if (contentType && contentType.includes("json")) {
    try { return new ApiError(status, JSON.parse(text)); } catch { /* not JSON after all */ }
  }
  return new ApiError(status, { title: `HTTP ${status}`, detail: text.slice(0, 300) || `HTTP ${status}` });
}

async function errorOf(response) {
  return errorFrom(response.status, await response.text(), response.headers.get("content-type"));
}

/** GET /v1/session: {token_required, authenticated}, or null when the service has no such route. */
export async function session() {
  const response = await fetch("/v1/session", { credentials: "same-origin" });
  hasSessionRoute = !(response.status === 404 || response.status === 405);
  if (!hasSessionRoute) return null;
  if (!response.ok) throw await errorOf(response);
  return response.json();
}

/** Exchange the token for the session cookie; null when taken, else why not. */
async function exchange(token) {
  if (hasSessionRoute === null) await session().catch(() => null);
  if (!hasSessionRoute) {
    bearer = token;
    return null;
  }
  const response = await fetch("/v1/session", {
    method: "POST", credentials: "same-origin", body: JSON.stringify({ token }),
    headers: { "Content-Type": "application/json", "X-Terrex-CSRF": "1" },
  });
  if (response.ok) return null;
  return (await errorOf(response)).message;
}

/** Ask for the token until the service takes it (true) or the user cancels (false). One
 * prompt at a time: requests refused together wait for the same answer. */
export function login(message) {
  if (!pendingLogin) {
    pendingLogin = (async () => {
      let reason = message;
      for (;;) {
        const token = await askToken(reason);
        if (token === null) return false;
        reason = await exchange(token);
        if (reason === null) {
          signedIn();
          return true;
        }
      }
    })().finally(() => { pendingLogin = null; });
  }
  return pendingLogin;
}

/** DELETE /v1/session (and forget a bearer token). */
export async function logout() {
  bearer = null;
  const response = await fetch("/v1/session", { method: "DELETE", credentials: "same-origin", headers: headersFor("DELETE") });
  if (!response.ok && response.status !== 404 && response.status !== 405) throw await errorOf(response);
}

const NEEDS_TOKEN = "This service needs a token.";

/** One API call. ``json`` is sent as a JSON body; ``as`` is "json", "buffer" or "response".
 * A 401 asks for the token once and repeats the call. */
export async function api(method, path, { json, as = "json" } = {}) {
  for (let attempt = 0; ; attempt += 1) {
    const init = { method, credentials: "same-origin", headers: headersFor(method) };
    if (json !== undefined) {
      init.body = JSON.stringify(json);
      init.headers.set("Content-Type", "application/json");
    }
    const response = await fetch(path, init);
    if (response.status === 401 && attempt === 0 && await login(NEEDS_TOKEN)) continue;
    if (!response.ok) throw await errorOf(response);
    if (as === "response") return response;
    if (response.status === 204) return null;
    return as === "buffer" ? response.arrayBuffer() : response.json();
  }
}

/** POST a FormData with XMLHttpRequest, reporting upload progress as onProgress(fraction). */
export function upload(path, form, onProgress) {
  const send = () => new Promise((resolve, reject) => {
    const xhr = new XMLHttpRequest();
    xhr.open("POST", path);
    xhr.withCredentials = true;
    headersFor("POST").forEach((value, name) => xhr.setRequestHeader(name, value));
    xhr.upload.onprogress = (event) => { if (event.lengthComputable) onProgress(event.loaded / event.total); };
    xhr.onload = () => {
      if (xhr.status >= 200 && xhr.status < 300) resolve(JSON.parse(xhr.responseText));
      else reject(errorFrom(xhr.status, xhr.responseText, xhr.getResponseHeader("content-type")));
    };
    xhr.onerror = () => reject(new ApiError(0, { detail: "the upload failed: the service did not answer" }));
    xhr.send(form);
  });
  return send().catch(async (error) => {
    if (error.status === 401 && await login(NEEDS_TOKEN)) return send();
    throw error;
  });
}
