// Validate .glb (or .gltf) files with the Khronos glTF Validator and print its JSON report.
//
//   node tools/gltf-validator/validate.mjs FILE [FILE ...]
//
// One file prints its report (an object); several print an array of reports, in argument order.
// Every issue is listed (no cap) and the report has no timestamp, so that runs compare byte for byte.
// Exit status: 0 when no report has errors, 1 when one has, 2 for a usage or read error.
import { readFile } from "node:fs/promises";
import { basename } from "node:path";

import validator from "gltf-validator";

async function report(path) {
  const bytes = new Uint8Array(await readFile(path));
  return validator.validateBytes(bytes, { uri: basename(path), maxIssues: 0, writeTimestamp: false });
}

const paths = process.argv.slice(2);
if (paths.length === 0) {
  console.error("usage: node validate.mjs FILE [FILE ...]");
  process.exit(2);
}
let reports;
try {
  reports = await Promise.all(paths.map(report));
} catch (err) {
  console.error(`gltf-validator: ${err}`);
  process.exit(2);
}
console.log(JSON.stringify(reports.length === 1 ? reports[0] : reports, null, 2));
process.exit(reports.some((r) => r.issues.numErrors > 0) ? 1 : 0);
