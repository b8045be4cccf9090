// Runs the Khronos glTF-Validator (an independent reader of the glTF 2.0 spec) on GLB files and
// prints its error / warning counts and first messages; exits non-zero when any file has errors.
//
//   npm install gltf-validator@2.0.0-dev.3.10
//   node tools/reference/validate_glb.js tests/fixtures/glb/small.glb demo_out/reconstruction/scene.glb
const validator = require('gltf-validator');
const fs = require('fs');

(async () => {
  let failed = false;
  for (const file of process.argv.slice(2)) {
    const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)));
    const i = report.issues;
    console.log(`${file}: ${i.numErrors} errors, ${i.numWarnings} warnings, ${i.numInfos} infos, ${i.numHints} hints`);
    for (const m of i.messages.slice(0, 10)) {
      console.log(`  ${m.severity} ${m.code} ${m.pointer || ''}: ${m.message}`);
    }
    failed = failed || i.numErrors > 0;
  }
  process.exit(failed ? 1 : 0);
})();
