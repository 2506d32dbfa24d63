// Validates .glb files with the Khronos glTF validator; prints one JSON line per file with the
// counts of errors and warnings, and exits non-zero if any file has an error.
// Usage: node validate_gltf.mjs FILE.glb...
import { readFile } from "node:fs/promises";
import validator from "gltf-validator";

let failed = false;
for (const file of process.argv.slice(2)) {
  const bytes = new Uint8Array(await readFile(file));
  const report = await validator.validateBytes(bytes);
  const { numErrors, numWarnings } = report.issues;
  const errors = report.issues.messages.filter((m) => m.severity === 0).map((m) => `${m.code} ${m.pointer ?? ""} ${m.message}`);
  console.log(JSON.stringify({ file, numErrors, numWarnings, errors, validator: report.validatorVersion }));
  failed ||= numErrors > 0;
}
process.exit(failed ? 1 : 0);
