// What a tileset asks of the viewer, read from its JSON alone: the contents of a tile (3D Tiles 1.1
// `contents`, 1.0's 3DTILES_multiple_contents, or the single `content`) and the required extensions
// the viewer does not implement.

// Tileset extensions the viewer draws correctly when a tileset requires them (glTF extensions are
// the glTF loader's business and are not listed here).
export const SUPPORTED_TILESET_EXTENSIONS = ['3DTILES_content_gltf'];

// [{ uri, ... }] in the tileset's order; [] for a tile without content.
export function tileContents(tile) {
  if (Array.isArray(tile.contents)) return tile.contents;
  const extension = tile.extensions?.['3DTILES_multiple_contents'];
  // The extension's drafts named the array `content`; the last one `contents`.
  const fromExtension = extension?.contents ?? extension?.content;
  if (Array.isArray(fromExtension)) return fromExtension;
  return tile.content ? [tile.content] : [];
}

// The extension of a URI's path ('glb', 'json', ...), lower case; '' when it has none.
export function uriExtension(uri) {
  const path = String(uri).split(/[?#]/)[0];
  const match = path.match(/\.([^./]+)$/);
  return match ? match[1].toLowerCase() : '';
}

export function isGltfUri(uri) {
  return ['glb', 'gltf'].includes(uriExtension(uri));
}

// Splits a tile's contents into the one the tiles renderer loads (the first glTF one, else the first)
// and the others, which the viewer adds to it; null for a tile without content.
export function splitContents(contents) {
  if (contents.length === 0) return null;
  const index = Math.max(0, contents.findIndex((content) => isGltfUri(content.uri)));
  return { primary: contents[index], others: contents.filter((_, i) => i !== index) };
}

// The extensions a tileset requires that the viewer does not support, in the tileset's order.
export function unsupportedRequiredExtensions(tileset, supported = SUPPORTED_TILESET_EXTENSIONS) {
  const required = Array.isArray(tileset?.extensionsRequired) ? tileset.extensionsRequired : [];
  return required.filter((name) => !supported.includes(name));
}
