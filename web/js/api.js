// REST calls with the operator token. Every error comes back as an ApiError carrying the server's
// own message ({"error": "..."}), so panels can show exactly why a request was refused.

import { TOKEN_KEY } from "./protocol.js";

/** A refused or failed request: `status` is the HTTP status (0 when the server is unreachable). */
export class ApiError extends Error {
  /**
   * @param {number} status
   * @param {string} message
   */
  constructor(status, message) {
    super(message);
    this.status = status;
  }

  /** "409 Conflict: a session is already running" — what the panels display. */
  describe() {
    const names = { 0: "no connection", 400: "Bad request", 401: "Not authorised", 404: "Not found",
      409: "Conflict", 422: "Invalid", 503: "Unavailable" };
    const name = names[this.status] ?? "Error";
    return this.status ? `${this.status} ${name}: ${this.message}` : `${name}: ${this.message}`;
  }
}

/** The stored operator token, or "" when not logged in. */
export function token() {
  try {
    return localStorage.getItem(TOKEN_KEY) ?? "";
  } catch {
    return ""; // storage disabled: behave as logged out
  }
}

/** Stores (or with "" forgets) the operator token. */
export function setToken(value) {
  if (value) localStorage.setItem(TOKEN_KEY, value);
  else localStorage.removeItem(TOKEN_KEY);
}

/**
 * One request. Resolves to the parsed JSON body (null for an empty one), rejects with ApiError.
 * @param {"GET"|"POST"|"PUT"} method
 * @param {string} path
 * @param {any} [body] Serialized as JSON when given.
 */
export async function request(method, path, body) {
  const headers = {};
  const t = token();
  if (t && method !== "GET") headers.Authorization = `Bearer ${t}`;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  let resp;
  try {
    resp = await fetch(path, {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
      cache: "no-store",
    });
  } catch (e) {
    throw new ApiError(0, `the console does not answer (${e.message})`);
  }
  const text = await resp.text();
  let json = null;
  if (text) {
    try {
      json = JSON.parse(text);
    } catch {
      json = null;
    }
  }
  if (!resp.ok) {
    throw new ApiError(resp.status, json?.error ?? (text || resp.statusText));
  }
  return json;
}

export const get = (path) => request("GET", path);
export const post = (path, body) => request("POST", path, body);
export const put = (path, body) => request("PUT", path, body);

/**
 * Checks a token without changing anything. There is no dedicated endpoint yet, so it posts an
 * empty (invalid) key request: the token is checked before the body, so 401 means a wrong token
 * and 422/400 means the token passed (and nothing was pressed).
 * @param {string} candidate
 * @returns {Promise<boolean>}
 */
export async function checkToken(candidate) {
  const resp = await fetch("/api/key", {
    method: "POST",
    headers: { Authorization: `Bearer ${candidate}`, "Content-Type": "application/json" },
    body: "{}",
    cache: "no-store",
  });
  if (resp.status === 401) return false;
  if (resp.status === 400 || resp.status === 422 || resp.ok) return true;
  throw new ApiError(resp.status, `unexpected answer while checking the token`);
}
