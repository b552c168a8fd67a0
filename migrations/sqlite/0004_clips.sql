-- Clip jobs (src/service/clip_job.rs): NULL for a job of one image; for a clip, a JSON object
-- {"frames": N, "fps": R or null, "parts": K, "source": "animation" | "video" | "stills"}
-- read at submission. A clip of K > 1 parts stores part k > 0 at jobs/<id>/input-<k>.
ALTER TABLE jobs ADD COLUMN clip TEXT;
