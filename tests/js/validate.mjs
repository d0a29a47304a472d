// Validates a glTF/GLB file with the Khronos glTF validator (npm gltf-validator, the official
// validator compiled to JS) and prints a JSON summary on stdout:
//   {"file", "numErrors", "numWarnings", "numInfos", "numHints", "info", "messages": [...]}
// Exit status: 0 when the validator reports no errors, 1 on any error, 2 on usage / IO failure.
// Usage: node tests/js/validate.mjs FILE.glb [--max-warnings N]
import { readFile } from 'node:fs/promises';
import path from 'node:path';
import validator from 'gltf-validator';

const SEVERITY = ['error', 'warning', 'info', 'hint'];

async function main() {
  const args = process.argv.slice(2);
  const file = args.find((a) => !a.startsWith('--'));
  const maxWarningsAt = args.indexOf('--max-warnings');
  const maxWarnings = maxWarningsAt >= 0 ? Number(args[maxWarningsAt + 1]) : Infinity;
  if (!file || Number.isNaN(maxWarnings)) {
    console.error('usage: node validate.mjs FILE.glb [--max-warnings N]');
    return 2;
  }
  const bytes = new Uint8Array(await readFile(file));
  const dir = path.dirname(path.resolve(file));
  const report = await validator.validateBytes(bytes, {
    uri: path.basename(file),
    maxIssues: 0,
    // External resources of a .gltf are read from its folder (GLBs written by zeroscene have none).
    externalResourceFunction: async (uri) => {
      const resolved = path.resolve(dir, decodeURIComponent(uri));
      if (!resolved.startsWith(dir + path.sep)) throw new Error(`refusing ${uri}`);
      return new Uint8Array(await readFile(resolved));
    },
  });
  const issues = report.issues;
  const summary = {
    file,
    validatorVersion: report.validatorVersion,
    numErrors: issues.numErrors,
    numWarnings: issues.numWarnings,
    numInfos: issues.numInfos,
    numHints: issues.numHints,
    info: report.info,
    messages: issues.messages.map((m) => ({
      code: m.code,
      severity: SEVERITY[m.severity] ?? m.severity,
      pointer: m.pointer,
      message: m.message,
    })),
  };
  console.log(JSON.stringify(summary, null, 2));
  if (issues.numErrors > 0) return 1;
  if (issues.numWarnings > maxWarnings) return 1;
  return 0;
}

main().then(
  (code) => process.exit(code),
  (err) => {
    console.error(`validate.mjs: ${err && err.stack ? err.stack : err}`);
    process.exit(2);
  },
);
