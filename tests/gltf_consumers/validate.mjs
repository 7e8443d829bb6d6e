// Validates a glTF file (and the files its URIs name, beside it) with the
// Khronos glTF validator. Prints the report's counts and messages as JSON;
// exits 1 on any error or warning.
//   node validate.mjs BUNDLE/material.gltf
import fs from 'node:fs';
import path from 'node:path';
import validator from 'gltf-validator';

const file = process.argv[2];
const dir = path.dirname(file);
const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)), {
  uri: file,
  externalResourceFunction: (uri) => new Promise((resolve, reject) => {
    try {
      resolve(new Uint8Array(fs.readFileSync(path.join(dir, decodeURIComponent(uri)))));
    } catch (e) {
      reject(e.toString());
    }
  }),
});
const i = report.issues;
console.log(JSON.stringify({
  errors: i.numErrors, warnings: i.numWarnings, infos: i.numInfos, hints: i.numHints,
  messages: i.messages.map((m) => `${m.severity} ${m.code} ${m.pointer ?? ''}: ${m.message}`),
  extensionsUsed: report.info?.extensionsUsed ?? [],
}));
process.exit(i.numErrors > 0 || i.numWarnings > 0 ? 1 : 0);
