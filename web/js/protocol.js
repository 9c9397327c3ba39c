// Mirrors server/src/wire.rs. Change both together.

/**
 * @typedef {Object} Health
 * @property {"ok"} status
 * @property {string} version
 */
export {};
