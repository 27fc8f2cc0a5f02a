"""Checks the VLM emulator with the official `openai` Python client.

    navi-vlm-emulator --listen 127.0.0.1:18089 --script 429 --retry-after-ms 50 &
    python3 services/reasoning/scripts/openai_client_smoke.py [BASE_URL]

The first request gets a 429 that the client retries; the decompose prompt is
answered with navi-rules; a prompt without the Navi marker gets plain text.
"""
import os
import sys
import json
from openai import OpenAI
base = sys.argv[1] if len(sys.argv) > 1 else "http://127.0.0.1:18089/v1"
c = OpenAI(base_url=base, api_key="unused", max_retries=3)
print([m.id for m in c.models.list().data])
system = open(os.path.join(os.path.dirname(__file__), "..", "prompts", "decompose.v1.md")).read()
r = c.chat.completions.create(model="emu", messages=[
    {"role": "system", "content": system},
    {"role": "user", "content": [{"type": "text", "text": "<input>\n" + json.dumps({"instruction": "Exit the bathroom, wait at the white rug in the hallway."}) + "\n</input>"},
                                  {"type": "image_url", "image_url": {"url": "data:image/png;base64,iVBORw0KGgo="}}]}],
    response_format={"type": "json_object"})
print(r.usage)
print(json.loads(r.choices[0].message.content)["sub_goals"][-1])
r = c.chat.completions.create(model="emu", messages=[{"role": "user", "content": "hello"}])
print(r.choices[0].message.content)
