// The W3C Web Annotation bodies of a deterioration annotation (classifying: the disease concept,
// assessing: the severity, describing: the note) and how its server-side measurement reads.
import { formatMetres, formatSquareMetres } from '../annotation_geometry.js';

export function bodyOf(annotation, purpose) {
  const bodies = Array.isArray(annotation.body) ? annotation.body : [annotation.body];
  return bodies.find((body) => body && body.purpose === purpose) || null;
}

// The bodies the annotation form saves; a note is tagged Chinese when it holds CJK characters.
export function annotationBodies({ concept, severity, description }) {
  const body = [
    { type: 'SpecificResource', purpose: 'classifying', source: concept },
    { type: 'Assessment', purpose: 'assessing', severity },
  ];
  if (description) {
    body.push({ type: 'TextualBody', purpose: 'describing', value: description, language: /[\u3400-\u9fff]/.test(description) ? 'zh' : 'en' });
  }
  return body;
}

export function describeMeasurement(annotation, kind) {
  const m = annotation.measurement;
  if (!m || kind === 'point') return '';
  // The server keeps an annotation it could not measure on the surface without a figure, and says why.
  if (m.method === 'unmeasured') return `not measured: ${m.reason}`;
  const onSurface = typeof m.method === 'string' && m.method.startsWith('surface');
  const how = onSurface ? 'on the full-resolution surface' : 'from the vertices (not measured on the surface)';
  return kind === 'polygon' ? `area ${formatSquareMetres(m.area)} ${how}` : `length ${formatMetres(m.length)} ${how}`;
}
