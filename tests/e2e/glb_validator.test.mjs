// Khronos glTF validator over the glb files Tessera writes.
//
// Which files: every *.glb under $GLB_DIR, or, by default, under <build>/glb-samples, which the
// unit tests (GlbWriter.*) fill with samples of every writer variant (plain/Draco, textured,
// vertex colours, 16/32-bit indices). The build folder is found as the parent of
// $TESSERA_WORK_DIR (ctest sets it to <build>/e2e-work). No files → the test fails, so a
// missing sample set never passes silently. GlbWriter.KhronosValidatorAcceptsSamples runs this
// file too, so an invalid glb fails the unit tests regardless of ctest's order.
//
// Pass criterion: zero errors and zero warnings (infos and hints are printed, not fatal).
import { test } from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import validator from 'gltf-validator';

function sampleDir() {
  if (process.env.GLB_DIR) return process.env.GLB_DIR;
  if (process.env.TESSERA_WORK_DIR) {
    return path.join(path.dirname(process.env.TESSERA_WORK_DIR), 'glb-samples');
  }
  return null;
}

function listGlbs(dir) {
  const out = [];
  for (const entry of fs.readdirSync(dir, { withFileTypes: true })) {
    const p = path.join(dir, entry.name);
    if (entry.isDirectory()) out.push(...listGlbs(p));
    else if (entry.name.endsWith('.glb')) out.push(p);
  }
  return out.sort();
}

const dir = sampleDir();

test('glb samples exist', () => {
  assert.ok(dir, 'set GLB_DIR (or TESSERA_WORK_DIR) to the folder of glb files to validate');
  assert.ok(fs.existsSync(dir), `${dir} does not exist: run tessera_unit_tests --gtest_filter='Glb*' first`);
  assert.ok(listGlbs(dir).length > 0, `no *.glb under ${dir}: run tessera_unit_tests first`);
});

for (const file of dir && fs.existsSync(dir) ? listGlbs(dir) : []) {
  test(`Khronos validator: ${path.relative(dir, file)}`, async () => {
    const bytes = new Uint8Array(fs.readFileSync(file));
    const report = await validator.validateBytes(bytes, {
      uri: path.basename(file),
      maxIssues: 0,
      externalResourceFunction: (uri) =>
        Promise.reject(new Error(`glb must be self-contained, it references ${uri}`)),
    });
    const issues = report.issues;
    const serious = issues.messages.filter((m) => m.severity <= 1);
    for (const m of issues.messages) {
      const level = ['error', 'warning', 'info', 'hint'][m.severity];
      console.log(`  ${level} ${m.code} ${m.pointer ?? ''}: ${m.message}`);
    }
    assert.equal(issues.numErrors, 0, `${file}: ${issues.numErrors} errors`);
    assert.equal(issues.numWarnings, 0, `${file}: ${issues.numWarnings} warnings: ` +
      serious.map((m) => m.code).join(', '));
  });
}
