// 3D Tiles 1.1 multiple contents for 3d-tiles-renderer, which loads one content per tile: the tile's
// first glTF content becomes its `content`, and the other contents' scenes are added to that one's
// scene as it loads, so they are drawn, culled, cached and disposed of together as one tile.
import { Group } from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';
import { isGltfUri, splitContents, tileContents, uriExtension } from './tileset_contents.js';

export class MultipleContentsPlugin {
  constructor() {
    this.name = 'TESSERA_MULTIPLE_CONTENTS';
    this.others = new WeakMap();   // tile → the contents loaded besides its `content`
  }

  init(tiles) {
    this.tiles = tiles;
  }

  // Runs before ImplicitTilingPlugin's (registered after this one), which reads `content` as the
  // implicit tiles' content template.
  preprocessNode(tile) {
    if (tile.content) return;
    const contents = tileContents(tile);
    const split = splitContents(contents);
    if (!split) return;
    // Reported as the tile's load error (a throw here would stop the renderer's node processing).
    const refuse = (message) => this.tiles.dispatchEvent({ type: 'load-error', tile, error: new Error(message), url: split.primary.uri });
    if (tile.implicitTiling && contents.length > 1) {
      refuse('implicit tiling with several contents per tile is not supported by this viewer');
      return;
    }
    const external = contents.find((content) => /json$/.test(uriExtension(content.uri)));
    if (external && contents.length > 1) {
      refuse(`a tile's multiple contents include the external tileset ${external.uri}, which this viewer does not support`);
      return;
    }
    tile.content = split.primary;
    if (split.others.length) this.others.set(tile, split.others);
    if (tile.implicitTiling) return;
    // The renderer has already classified the tile as empty; it loads content now.
    const unrenderable = /json$/.test(uriExtension(split.primary.uri));
    Object.assign(tile.internal, { hasContent: true, hasRenderableContent: !unrenderable, hasUnrenderableContent: unrenderable });
    if (!unrenderable) tile.internal.depthFromRenderedParent++;
  }

  async processTileModel(scene, tile) {
    const others = this.others.get(tile);
    if (!others) return;
    if (!isGltfUri(tile.content.uri)) {
      // Another format's scene carries its own axis and centre transforms, which glTF scenes added to it would inherit.
      throw new Error(`tile contents ${[tile.content, ...others].map((c) => c.uri).join(', ')}: this viewer combines several contents of a tile only when one is glTF`);
    }
    const models = await Promise.all(others.map((content) => this.loadGltf(content.uri, tile)));
    scene.add(...models);
  }

  async loadGltf(uri, tile) {
    const { tiles } = this;
    let url = new URL(uri, `${tile.internal.basePath}/`).toString();
    tiles.invokeAllPlugins((plugin) => { url = plugin.preprocessURL ? plugin.preprocessURL(url, tile) : url; });
    const response = await tiles.invokeOnePlugin((plugin) => plugin.fetchData && plugin.fetchData(url, { ...tiles.fetchOptions }));
    if (!response.ok) throw new Error(`content ${uri} of a tile with multiple contents: the server answered ${response.status}`);
    const buffer = await response.arrayBuffer();
    const magic = new TextDecoder().decode(new Uint8Array(buffer, 0, Math.min(4, buffer.byteLength)));
    if (magic !== 'glTF' && !isGltfUri(uri)) {
      throw new Error(`content ${uri} of a tile with multiple contents is not glTF, the only kind this viewer combines`);
    }
    // The loader the glTF extensions plugin registered (with Draco), as the renderer's own glTF parse uses.
    const loader = tiles.manager.getHandler('path.glb') ?? new GLTFLoader(tiles.manager);
    const gltf = await loader.parseAsync(buffer, url.replace(/[^/]*([?#].*)?$/, ''));
    return gltf.scene ?? new Group();
  }
}
