// Validate a .glb/.gltf with the Khronos glTF-Validator; print its JSON report on stdout.
// Usage: node tests/js/validate.mjs FILE
import fs from 'node:fs';
import path from 'node:path';
import validator from 'gltf-validator';

const file = process.argv[2];
const folder = path.dirname(path.resolve(file));
const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)), {
  uri: path.basename(file),
  maxIssues: 0, // report every issue
  externalResourceFunction: (uri) => new Promise((resolve, reject) => {
    const target = path.resolve(folder, decodeURIComponent(uri));
    if (path.dirname(target) !== folder) {
      reject(new Error(`external resource outside the asset's folder: ${uri}`));
      return;
    }
    fs.readFile(target, (err, data) => (err ? reject(err) : resolve(new Uint8Array(data))));
  }),
});
process.stdout.write(JSON.stringify(report));
