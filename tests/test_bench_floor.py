"""The encoder's arithmetic floor (bulletrace bench --only floor) counts multiply-accumulates right."""

import pytest
import torch
from torch import nn

from bulletrace.bench.floor import count_macs
from bulletrace.vision.attention.net import AttentionNet, AttentionNetConfig


def test_count_macs_of_a_known_convolution_and_dense_layer():
    net = nn.Sequential(nn.Conv2d(3, 8, 3, padding=1), nn.Flatten(), nn.Linear(8 * 10 * 10, 2))
    # conv: 8 x 10 x 10 outputs x 27 taps; dense: 2 outputs x 800 inputs
    assert count_macs(net, torch.zeros(1, 3, 10, 10)) == 800 * 27 + 2 * 800


def test_the_attention_encoder_at_150x200_is_0_6_gmac():
    # stem 75x100x64x147, layer1 4 x 38x50x64x576, layer2 475x128x(576 + 64 + 3 x 1152), by hand
    by_hand = 75 * 100 * 64 * 147 + 4 * 38 * 50 * 64 * 576 + 19 * 25 * 128 * (576 + 64 + 3 * 1152)
    net = AttentionNet(AttentionNetConfig(input_size=(150, 200))).eval()
    assert count_macs(net.encoder, torch.zeros(1, 3, 150, 200)) == pytest.approx(by_hand, rel=1e-9)
