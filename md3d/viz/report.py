"""report.html: one self-contained page (no CDN, works offline) tying a sampling run together.

It holds an interactive 3D view of the occupancy and the paths (a small inline canvas renderer: drag to
rotate, wheel to zoom), the videos as frame strips scrubbed by one shared slider (so the generated video,
the overlay and the condition stay in step with the marker on the 3D path), the settings and the timings.
"""

from __future__ import annotations

import base64
import html
import io
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from md3d.utils.atomic import write_text_atomic

MAX_VOXELS = 12000
MAX_SIDE = 320


def _jpeg_uris(frames: np.ndarray, max_side: int = MAX_SIDE) -> list[str]:
    from PIL import Image

    out = []
    for frame in np.asarray(frames, dtype=np.uint8):
        im = Image.fromarray(frame)
        scale = max_side / max(im.size)
        if scale < 1:
            im = im.resize((max(1, round(im.width * scale)), max(1, round(im.height * scale))), Image.BILINEAR)
        elif scale >= 2:  # tiny videos: enlarge with hard edges so pixels stay readable
            k = int(scale)
            im = im.resize((im.width * k, im.height * k), Image.NEAREST)
        buf = io.BytesIO()
        im.save(buf, format="JPEG", quality=88)
        out.append("data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode("ascii"))
    return out


def _png_uri(path: str | os.PathLike) -> str:
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


def _voxel_centres(occupied: np.ndarray, origin: np.ndarray, voxel_size: float, limit: int, seed: int = 0) -> list:
    idx = np.argwhere(np.asarray(occupied, dtype=bool))
    if len(idx) > limit:  # keep the picture readable and the file small
        idx = idx[np.sort(np.random.default_rng(seed).choice(len(idx), limit, replace=False))]
    xyz = np.asarray(origin, dtype=np.float64) + (idx + 0.5) * float(voxel_size)
    return np.round(xyz, 4).tolist()


def scene_payload(
    occupied: np.ndarray | None,
    origin: Any,
    voxel_size: float,
    paths: Mapping[str, np.ndarray],
    points: Mapping[str, Sequence[float]] | None = None,
    object_voxels: np.ndarray | None = None,
    up: Sequence[float] = (0.0, -1.0, 0.0),
) -> dict[str, Any]:
    """The 3D part of the report: subsampled occupied voxel centres, named polylines and named points.

    Paths named 'gripper' and 'object' are the per-frame tracks (a marker follows the frame slider); others
    named '<initial|optimized> <approach|manipulate|return>' are drawn dashed / solid in their stage colour.
    `up` (camera frame, e.g. the table normal) is drawn pointing up.
    """
    payload: dict[str, Any] = {"voxel_size": float(voxel_size), "voxels": [], "object_voxels": [],
                               "up": [float(x) for x in up]}
    if occupied is not None:
        occ = np.asarray(occupied, dtype=bool)
        if object_voxels is not None:
            obj = np.asarray(object_voxels, dtype=bool)
            payload["object_voxels"] = _voxel_centres(obj, origin, voxel_size, MAX_VOXELS // 4)
            occ = occ & ~obj
        payload["voxels"] = _voxel_centres(occ, origin, voxel_size, MAX_VOXELS)
    payload["paths"] = {k: np.round(np.asarray(v, dtype=np.float64), 4).tolist() for k, v in paths.items()
                        if v is not None and len(v)}
    payload["points"] = {k: [float(x) for x in v] for k, v in (points or {}).items() if v is not None}
    return payload


def build_report_html(
    title: str,
    videos: Mapping[str, np.ndarray],
    scene: Mapping[str, Any],
    timings: Mapping[str, float],
    settings: str,
    info: Mapping[str, Any] | None = None,
    images: Mapping[str, str] | None = None,
    warnings: Sequence[str] = (),
) -> str:
    """The whole page as one string: `videos` name -> (T, H, W, 3) uint8, `scene` from scene_payload,
    `settings` as YAML text, `info` a flat dict of facts, `images` name -> PNG file (embedded inline),
    `warnings` shown in a banner under the title."""
    data = {
        "videos": {name: _jpeg_uris(frames) for name, frames in videos.items()},
        "scene": scene,
        "frames": int(max((len(v) for v in videos.values()), default=0)),
    }
    total = sum(v for k, v in timings.items() if "/" not in k) or 1e-12
    rows = "".join(
        f"<tr><td>{'&nbsp;&nbsp;' + html.escape(k.split('/', 1)[1]) if '/' in k else html.escape(k)}</td>"
        f"<td>{v:.3f}</td><td>{100 * v / total:.1f}%</td></tr>"
        for k, v in timings.items()
    )
    facts = "".join(f"<tr><td>{html.escape(str(k))}</td><td>{html.escape(str(v))}</td></tr>"
                    for k, v in (info or {}).items())
    pictures = "".join(
        f'<figure><img src="{_png_uri(src)}" alt="{html.escape(name)}"><figcaption>{html.escape(name)}'
        f"</figcaption></figure>" for name, src in (images or {}).items()
    )
    video_cells = "".join(
        f'<figure><img class="vid" data-video="{html.escape(name)}" alt="{html.escape(name)}">'
        f"<figcaption>{html.escape(name)}</figcaption></figure>" for name in videos
    )
    banner = "".join(f'<p class="warning"><b>warning:</b> {html.escape(w)}</p>' for w in warnings)
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    return (_TEMPLATE.replace("%TITLE%", html.escape(title))
            .replace("%VIDEOS%", video_cells).replace("%TIMINGS%", rows + f"<tr><th>total</th><th>{total:.3f}</th><th></th></tr>")
            .replace("%FACTS%", facts).replace("%PICTURES%", pictures)
            .replace("%SETTINGS%", html.escape(settings)).replace("%WARNINGS%", banner)
            .replace("%DATA%", payload))


def write_report(path: str | os.PathLike, **kwargs: Any) -> Path:
    """Write build_report_html(**kwargs) to `path` atomically."""
    return write_text_atomic(path, build_report_html(**kwargs))


_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>%TITLE%</title>
<style>
body{font-family:system-ui,sans-serif;margin:1.2em;background:#fafafa;color:#222}
h1{font-size:1.3em}h2{font-size:1.05em;margin-top:1.4em}
.row{display:flex;flex-wrap:wrap;gap:1em;align-items:flex-start}
figure{margin:0}figcaption{font-size:.85em;color:#555;text-align:center}
img.vid{image-rendering:pixelated;max-width:360px;border:1px solid #ccc;background:#000}
figure img{max-width:420px}
#view{border:1px solid #ccc;background:#fff;cursor:grab;touch-action:none}
table{border-collapse:collapse;font-size:.9em}td,th{border:1px solid #ddd;padding:2px 8px;text-align:left}
pre{background:#f0f0f0;padding:.6em;max-height:28em;overflow:auto;font-size:.8em}
.warning{background:#fff3cd;border:1px solid #e0a800;padding:.5em .8em;max-width:60em}
.legend span{display:inline-block;margin-right:1em;font-size:.85em}
.legend i{display:inline-block;width:.9em;height:.9em;margin-right:.3em;vertical-align:middle}
</style></head><body>
<h1>%TITLE%</h1>
%WARNINGS%
<div class="row">%VIDEOS%</div>
<p><button id="play">pause</button> frame <input id="frame" type="range" min="0" value="0" style="width:320px">
<span id="flabel"></span></p>
<h2>Scene and paths (drag to rotate, wheel to zoom, double-click to reset)</h2>
<div class="row"><canvas id="view" width="640" height="480"></canvas>
<div><div class="legend" id="legend"></div><table>%FACTS%</table></div></div>
<h2>Time per stage (seconds)</h2><table><tr><th>stage</th><th>seconds</th><th>share</th></tr>%TIMINGS%</table>
<h2>Pictures</h2><div class="row">%PICTURES%</div>
<h2>Settings</h2><pre>%SETTINGS%</pre>
<script id="data" type="application/json">%DATA%</script>
<script>
(function(){
const D=JSON.parse(document.getElementById('data').textContent);
const S=D.scene, N=Math.max(D.frames,1);
const slider=document.getElementById('frame'), label=document.getElementById('flabel');
slider.max=N-1;
const vids=[...document.querySelectorAll('img.vid')];
let frame=0, playing=true;
function show(f){frame=f;slider.value=f;label.textContent=(f+1)+' / '+N;
  for(const im of vids){const fr=D.videos[im.dataset.video];if(fr&&fr.length)im.src=fr[Math.min(f,fr.length-1)];}
  draw();}
slider.oninput=()=>{playing=false;btn.textContent='play';show(+slider.value);};
const btn=document.getElementById('play');
btn.onclick=()=>{playing=!playing;btn.textContent=playing?'pause':'play';};
// --- 3D view of camera-frame points (x right, y down, z forward) with S.up (the table normal) up.
const cv=document.getElementById('view'), ctx=cv.getContext('2d');
const all=[...S.voxels,...S.object_voxels];for(const k in S.paths)all.push(...S.paths[k]);
for(const k in S.points)all.push(S.points[k]);
let c=[0,0,0];if(all.length){for(const p of all)for(let i=0;i<3;i++)c[i]+=p[i]/all.length;}
let ext=1e-6;for(const p of all)ext=Math.max(ext,Math.hypot(p[0]-c[0],p[1]-c[1],p[2]-c[2]));
const VIEW=[-0.4,-0.6,1.2];let [yaw,pitch,zoom]=VIEW;  // seen from the front, above the table
const COL={gripper:'#ff4040',object:'#40a0ff'};
const STAGE={approach:'#aa7700',manipulate:'#7a4dbb',return:'#22885a'};
const stageColor=k=>STAGE[k.split(' ').pop()]||'#888';
const dotv=(a,b)=>a[0]*b[0]+a[1]*b[1]+a[2]*b[2];
const unit=a=>{const n=Math.hypot(a[0],a[1],a[2])||1;return[a[0]/n,a[1]/n,a[2]/n];};
const U=unit(S.up||[0,-1,0]);let F=[0,0,1];const fu=dotv(F,U);F=unit([F[0]-fu*U[0],F[1]-fu*U[1],F[2]-fu*U[2]]);
const R=[F[1]*U[2]-F[2]*U[1],F[2]*U[0]-F[0]*U[2],F[0]*U[1]-F[1]*U[0]];
function proj(p){const d=[(p[0]-c[0])/ext,(p[1]-c[1])/ext,(p[2]-c[2])/ext];const x=dotv(d,R),y=dotv(d,U),z=dotv(d,F);
  const cy=Math.cos(yaw),sy=Math.sin(yaw),cp=Math.cos(pitch),sp=Math.sin(pitch);
  const x1=cy*x+sy*z,z1=-sy*x+cy*z;const y2=cp*y-sp*z1,z2=sp*y+cp*z1;
  const s=Math.min(cv.width,cv.height)*0.45*zoom;return[cv.width/2+s*x1,cv.height/2-s*y2,z2];}
function line(pts,color,width,dash){if(!pts||pts.length<2)return;ctx.beginPath();ctx.setLineDash(dash||[]);
  ctx.strokeStyle=color;ctx.lineWidth=width;pts.forEach((p,i)=>{const q=proj(p);i?ctx.lineTo(q[0],q[1]):ctx.moveTo(q[0],q[1]);});
  ctx.stroke();ctx.setLineDash([]);}
function dot(p,color,r){const q=proj(p);ctx.beginPath();ctx.fillStyle=color;ctx.arc(q[0],q[1],r,0,7);ctx.fill();}
const height=p=>dotv([(p[0]-c[0])/ext,(p[1]-c[1])/ext,(p[2]-c[2])/ext],U);
const hs=S.voxels.map(height).sort((a,b)=>a-b);
const h0=hs.length?hs[Math.floor(0.2*hs.length)]:0, h1=hs.length?hs[hs.length-1]:1;
const VOX=S.voxels.map(p=>({p,t:Math.max(0,Math.min(1,(height(p)-h0)/Math.max(h1-h0,1e-9))),obj:false}))
  .concat(S.object_voxels.map(p=>({p,t:0,obj:true})));
function draw(){ctx.clearRect(0,0,cv.width,cv.height);
  const vs=VOX.map(v=>{const q=proj(v.p);return[q[0],q[1],q[2],v.t,v.obj];});
  vs.sort((a,b)=>b[2]-a[2]);const r=Math.max(1.5,zoom*S.voxel_size/ext*Math.min(cv.width,cv.height)*0.45);
  for(const q of vs){const depth=0.85+0.15*Math.max(-1,Math.min(1,q[2])),t=q[3];
    // grey at the table's height, warmer the higher a voxel stands above it; farther voxels lighter
    const rgb=[170+60*t,170-30*t,170-130*t].map(x=>Math.round(Math.min(255,x*depth)));
    ctx.fillStyle=q[4]?'rgba(64,160,255,0.9)':'rgba('+rgb.join(',')+',0.6)';ctx.fillRect(q[0]-r/2,q[1]-r/2,r,r);}
  for(const k in S.paths){if(k==='gripper'||k==='object')continue;const dashed=k.startsWith('initial');
    line(S.paths[k],stageColor(k),dashed?1.5:2.5,dashed?[5,4]:null);}
  for(const k of ['object','gripper']){if(S.paths[k]){line(S.paths[k],COL[k],2.5);
    const p=S.paths[k][Math.min(frame,S.paths[k].length-1)];dot(p,COL[k],6);}}
  for(const k in S.points){dot(S.points[k],'#222',3.5);const q=proj(S.points[k]);ctx.fillStyle='#222';
    ctx.font='12px sans-serif';ctx.fillText(k,q[0]+5,q[1]-5);}}
let drag=null;cv.onpointerdown=e=>{drag=[e.clientX,e.clientY];cv.setPointerCapture(e.pointerId);};
cv.onpointermove=e=>{if(!drag)return;yaw+=(e.clientX-drag[0])*0.01;pitch-=(e.clientY-drag[1])*0.01;
  pitch=Math.max(-1.55,Math.min(1.55,pitch));drag=[e.clientX,e.clientY];draw();};
cv.onpointerup=()=>{drag=null;};
cv.onwheel=e=>{e.preventDefault();zoom*=Math.exp(-e.deltaY*0.001);draw();};
cv.ondblclick=()=>{[yaw,pitch,zoom]=VIEW;draw();};
const lg=document.getElementById('legend');const items=[['gripper (per frame)',COL.gripper],['object (per frame)',COL.object]];
if(Object.keys(S.paths).some(k=>k!=='gripper'&&k!=='object'))for(const k in STAGE)items.push([k+' (dashed: A*, solid: optimised)',STAGE[k]]);
items.push(['occupied voxels (warmer = higher above the table)','#e6a028'],['object voxels','#40a0ff']);
lg.innerHTML=items.map(([k,col])=>'<span><i style="background:'+col+'"></i>'+k+'</span>').join('');
show(0);
setInterval(()=>{if(playing)show((frame+1)%N);},125);
})();
</script></body></html>
"""
