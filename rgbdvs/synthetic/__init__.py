"""Synthetic stand-in for the paper's CARLA data: street scenes rendered by ray casting.

`generate_sample(set, split, i)` draws one sample of set A/B; `Scene` + `render_sample`
render a hand-built scene. Modules: scene (boxes, ground, Scene), towns (the two maps),
camera (rig and RGB sensor), lighting (weather, time of day), render (ray casting,
shading), generate (sampling scenes, Sample, splits).
"""

from rgbdvs.synthetic.camera import CameraModel, CameraRig
from rgbdvs.synthetic.generate import (DEFAULT_SIZES, DT_NS, DT_S, Sample, SetSpec, generate_sample,
                                       generate_split, render_sample, sample_scene, split_spec)
from rgbdvs.synthetic.lighting import Lighting, make_lighting
from rgbdvs.synthetic.render import Frame, render_frame
from rgbdvs.synthetic.scene import Box, BoxArray, Scene, UniformGround
from rgbdvs.synthetic.towns import TOWNS, Town, TownConfig, get_town

__all__ = ["Box", "BoxArray", "CameraModel", "CameraRig", "DEFAULT_SIZES", "DT_NS", "DT_S", "Frame",
           "Lighting", "Sample", "Scene", "SetSpec", "TOWNS", "Town", "TownConfig", "UniformGround",
           "generate_sample", "generate_split", "get_town", "make_lighting", "render_frame",
           "render_sample", "sample_scene", "split_spec"]
