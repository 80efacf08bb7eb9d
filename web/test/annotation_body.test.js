import assert from 'node:assert/strict';
import { describe, test } from 'node:test';
import { annotationBodies, bodyOf, describeMeasurement } from '../src/atlas/annotation_body.js';

describe('annotation bodies', () => {
  test('the form\'s bodies: concept, severity, and a note tagged by its script', () => {
    assert.deepEqual(annotationBodies({ concept: 'crack', severity: 4, description: '' }), [
      { type: 'SpecificResource', purpose: 'classifying', source: 'crack' },
      { type: 'Assessment', purpose: 'assessing', severity: 4 },
    ]);
    assert.equal(annotationBodies({ concept: 'crack', severity: 1, description: '东壁裂隙' })[2].language, 'zh');
    assert.equal(annotationBodies({ concept: 'crack', severity: 1, description: 'east wall' })[2].language, 'en');
  });

  test('bodyOf finds a purpose in a body list or a single body', () => {
    const body = annotationBodies({ concept: 'flaking', severity: 2, description: 'note' });
    assert.equal(bodyOf({ body }, 'assessing').severity, 2);
    assert.equal(bodyOf({ body: body[0] }, 'classifying').source, 'flaking');
    assert.equal(bodyOf({ body }, 'tagging'), null);
  });

  test('a measurement reads as an area or a length, and says how it was measured', () => {
    const surface = { measurement: { method: 'surface-mesh', area: 0.5, length: 3 } };
    assert.equal(describeMeasurement(surface, 'polygon'), 'area 0.5000 m² on the full-resolution surface');
    assert.equal(describeMeasurement({ measurement: { method: 'vertices', length: 0.2 } }, 'line'),
      'length 20.0 cm from the vertices (not measured on the surface)');
    assert.equal(describeMeasurement({ measurement: { method: 'unmeasured', area: null, reason: 'the surface could not be loaded: x.glb' } }, 'polygon'),
      'not measured: the surface could not be loaded: x.glb');
    assert.equal(describeMeasurement(surface, 'point'), '');
    assert.equal(describeMeasurement({}, 'line'), '');
  });
});
