#!/usr/bin/env python3
"""The README's figure (docs/img/loop.png) from the output folder of one `vservo run`.

Frames of the run's animation (hand_side.png, an APNG: the hand camera on the left half, the side
camera on the right, one frame per 0.1 s of simulated time) side by side with captions, above the
run's error.png. Needs Pillow (tools/.venv-torch has it; any `pip install pillow` does).

    cargo run --release -p vservo -- run --out out/run
    python3 tools/dev/readme_figure.py out/run --hand 5.5:servoing --hand 8.0:converged \
        --side 3.0 --out docs/img/loop.png
"""
import argparse
import pathlib

from PIL import Image, ImageDraw, ImageFont

FONT = pathlib.Path(__file__).resolve().parents[2] / "crates/plot/assets/DejaVuSans.ttf"


def frame_at(path: pathlib.Path, t: float) -> Image.Image:
    """The animation frame shown at simulated time t (frame durations in ms). The file is opened
    afresh and its frames seeked in order: Pillow misreads an APNG's frame sequence when it
    rewinds."""
    anim = Image.open(path)
    if not getattr(anim, "is_animated", False):
        raise SystemExit(f"{path} is not animated (run without --no-animation)")
    elapsed = 0.0
    for i in range(anim.n_frames):
        anim.seek(i)
        anim.load()
        elapsed += anim.info.get("duration", 100) / 1000.0
        if elapsed > t + 1e-9:
            return anim.convert("RGB")
    raise SystemExit(f"the animation ends at {elapsed:.1f} s, before {t} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=pathlib.Path, help="vservo run --out folder")
    ap.add_argument("--hand", action="append", required=True,
                    help="T:caption, a hand-camera frame at T s (repeat)")
    ap.add_argument("--side", type=float, required=True, help="side-camera frame at this time (s)")
    ap.add_argument("--out", type=pathlib.Path, required=True)
    a = ap.parse_args()

    anim = a.run / "hand_side.png"
    w, h = Image.open(anim).size
    half = (w - 2) // 2  # the two cameras are separated by a 2 px rule
    tiles = []
    for spec in a.hand:
        t, _, caption = spec.partition(":")
        tiles.append((frame_at(anim, float(t)).crop((0, 0, half, h)),
                      f"hand camera, t = {float(t):.1f} s" + (f": {caption}" if caption else "")))
    side = frame_at(anim, a.side).crop((w - half, 0, w, h))
    tiles.append((side, f"side camera, t = {a.side:.1f} s"))

    err = Image.open(a.run / "error.png").convert("RGB")
    gap, cap = 2, 34
    width = max(len(tiles) * half + (len(tiles) - 1) * gap, err.width)
    out = Image.new("RGB", (width, h + cap + err.height), "white")
    draw = ImageDraw.Draw(out)
    font = ImageFont.truetype(str(FONT), 15)
    for i, (img, caption) in enumerate(tiles):
        x = i * (half + gap)
        out.paste(img, (x, 0))
        draw.text((x + 6, h + 5), caption, fill="black", font=font)
    out.paste(err, ((width - err.width) // 2, h + cap))
    tmp = a.out.with_suffix(".tmp.png")
    out.save(tmp, optimize=True)
    tmp.replace(a.out)
    print(f"wrote {a.out} ({out.width} x {out.height})")


if __name__ == "__main__":
    main()
