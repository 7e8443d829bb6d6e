// Loads a glTF file with three.js's own GLTFLoader under Node: the document,
// its embedded buffer and its PNG textures. The loader takes its
// ImageBitmapLoader path; what a browser provides is stood in for: `fetch`
// gets each texture as a data: URL, a PNG decoder plays createImageBitmap.
// Prints what three.js built (material class, factors, texture sizes) as
// JSON; exits 1 unless it is a MeshPhysicalMaterial with the colour, normal,
// roughness/metalness and anisotropy maps and the specular extension read.
//   node three_load.mjs BUNDLE/material.gltf
import fs from 'node:fs';
import path from 'node:path';
import { PNG } from 'pngjs';
import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';

const file = process.argv[2];
const dir = path.dirname(file);
globalThis.self = globalThis;
globalThis.ProgressEvent ??= class ProgressEvent extends Event {
  constructor(type, init = {}) { super(type); Object.assign(this, init); }
};
globalThis.createImageBitmap = async (blob) => {
  const png = PNG.sync.read(Buffer.from(await blob.arrayBuffer()));
  return { width: png.width, height: png.height, data: png.data, close() {} };
};
const manager = new THREE.LoadingManager();
manager.setURLModifier((url) => {
  if (url.startsWith('data:')) return url;
  const name = decodeURIComponent(url.replace(/^.*[\\/]/, ''));
  return 'data:image/png;base64,' + fs.readFileSync(path.join(dir, name)).toString('base64');
});
new GLTFLoader(manager).parse(fs.readFileSync(file, 'utf8'), dir + '/', (gltf) => {
  const meshes = [];
  gltf.scene.traverse((o) => { if (o.isMesh) meshes.push(o); });
  const m = meshes[0]?.material;
  const size = (t) => (t ? [t.image.width, t.image.height] : null);
  const out = {
    meshes: meshes.length,
    triangles: meshes[0] ? meshes[0].geometry.index.count / 3 : 0,
    attributes: meshes[0] ? Object.keys(meshes[0].geometry.attributes).sort() : [],
    material: m?.type, name: m?.name,
    metalness: m?.metalness, roughness: m?.roughness,
    anisotropy: m?.anisotropy, specularIntensity: m?.specularIntensity, specularColor: m?.specularColor?.toArray(),
    map: size(m?.map), normalMap: size(m?.normalMap), roughnessMap: size(m?.roughnessMap),
    metalnessMap: size(m?.metalnessMap), anisotropyMap: size(m?.anisotropyMap),
  };
  console.log(JSON.stringify(out));
  const ok = out.material === 'MeshPhysicalMaterial' && out.map && out.normalMap && out.roughnessMap && out.anisotropyMap
    && out.specularColor !== undefined && out.attributes.includes('tangent');
  process.exit(ok ? 0 : 1);
}, (e) => {
  console.error(`three.js could not load ${file}: ${e}`);
  process.exit(1);
});
