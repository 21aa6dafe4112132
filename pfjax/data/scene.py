"""Walking a scene's records: the keyframe chain, each keyframe's sensors, annotation chains."""
from __future__ import annotations

from pfjax.data.tables import Tables
from pfjax.errors import DatasetError


def scene_samples(tables: Tables, scene: dict) -> list[dict]:
    """The scene's keyframes first -> last by ``next``; a broken prev/next chain is an error."""
    f_sample, f_scene = tables.file("sample"), tables.file("scene")
    samples_t = tables.tables["sample"]
    out, seen = [], set()
    tok, prev_tok, field, owner = scene["first_sample_token"], "", "first_sample_token", (f_scene, scene["token"])
    while tok:
        rec = samples_t.get(tok)
        if rec is None:
            raise DatasetError("broken prev/next chain: reference to a missing sample", file=owner[0],
                               token=owner[1], field=field, value=tok)
        if tok in seen:
            raise DatasetError("broken prev/next chain: cycle", file=f_sample, token=prev_tok, field="next", value=tok)
        if rec["prev"] != prev_tok:
            raise DatasetError(f"broken prev/next chain: prev should be {prev_tok!r}", file=f_sample, token=tok,
                               field="prev", value=rec["prev"])
        if rec["scene_token"] != scene["token"]:
            raise DatasetError(f"sample of scene {scene['token']} chain belongs to another scene", file=f_sample,
                               token=tok, field="scene_token", value=rec["scene_token"])
        if out and rec["timestamp"] <= out[-1]["timestamp"]:
            raise DatasetError("keyframe timestamps not increasing", file=f_sample, token=tok, field="timestamp",
                               value=rec["timestamp"])
        seen.add(tok)
        out.append(rec)
        prev_tok, tok, field, owner = tok, rec["next"], "next", (f_sample, tok)
    if not out:
        raise DatasetError("scene has no samples", file=f_scene, token=scene["token"], field="first_sample_token",
                           value=scene["first_sample_token"])
    if out[-1]["token"] != scene["last_sample_token"]:
        raise DatasetError(f"broken prev/next chain: the chain from first_sample_token ends at {out[-1]['token']}",
                           file=f_scene, token=scene["token"], field="last_sample_token",
                           value=scene["last_sample_token"])
    return out


def keyframe_sample_data(tables: Tables, sample: dict, channels) -> dict:
    """channel -> the keyframe sample_data record of ``sample`` (sweeps are ignored)."""
    found = {}
    for sd in tables.sample_data_of_sample.get(sample["token"], []):
        if not sd["is_key_frame"]:
            continue
        ch = tables.channel(sd)
        if ch in found:
            raise DatasetError(f"two keyframe sample_data records for {ch}", file=tables.file("sample_data"),
                               token=sd["token"], field="sample_token", value=sample["token"])
        found[ch] = sd
    for ch in channels:
        if ch not in found:
            raise DatasetError(f"sample has no keyframe sample_data for sensor {ch}", file=tables.file("sample_data"),
                               token=sample["token"], field="channel", value=ch)
    return found


def annotation_neighbours(tables: Tables, ann: dict):
    """(prev, next) sample_annotation records of ``ann`` (None at chain ends), checked both ways."""
    anns = tables.tables["sample_annotation"]
    f_ann = tables.file("sample_annotation")
    out = []
    for field, back in (("prev", "next"), ("next", "prev")):
        tok = ann[field]
        if not tok:
            out.append(None)
            continue
        other = anns.get(tok)
        if other is None:
            raise DatasetError("broken prev/next chain: reference to a missing sample_annotation", file=f_ann,
                               token=ann["token"], field=field, value=tok)
        if other.get(back) != ann["token"] or other.get("instance_token") != ann["instance_token"]:
            raise DatasetError(f"broken prev/next chain: {tok}.{back} does not point back (or another instance)",
                               file=f_ann, token=ann["token"], field=field, value=tok)
        out.append(other)
    return tuple(out)
