"""What a person sees in a report.html: its visible text, parsed (no browser needed)."""
from html.parser import HTMLParser


class VisibleText(HTMLParser):
    """Collects the text a browser shows: not <style>/<script>/<head>, and the content of a
    closed <details> only after its <summary> when ``open_details``. ``sections`` maps each
    <h2> heading to the text under it; ``captions`` / ``images`` the figures."""

    SKIP = ('style', 'script', 'title')

    def __init__(self, open_details=False):
        super().__init__()
        self.open_details = open_details
        self.parts = []
        self._sections = {}
        self.captions = []
        self.images = []
        self.pre = []
        self._skip = 0
        self._details = 0
        self._in_summary = False
        self._heading = None
        self._in = []

    def handle_starttag(self, tag, attrs):
        self._in.append(tag)
        if tag in self.SKIP:
            self._skip += 1
        elif tag == 'details' and 'open' not in dict(attrs):
            self._details += 1
        elif tag == 'summary':
            self._in_summary = True
        elif tag == 'img':
            self.images.append(dict(attrs))
        elif tag in ('h2',):
            self._heading = ''
        elif tag == 'figcaption':
            self.captions.append('')
        elif tag == 'pre':
            self.pre.append('')

    def handle_endtag(self, tag):
        if self._in and self._in[-1] == tag:
            self._in.pop()
        if tag in self.SKIP:
            self._skip -= 1
        elif tag == 'details':
            self._details = max(0, self._details - 1)
        elif tag == 'summary':
            self._in_summary = False
        elif tag == 'h2' and self._heading is not None:
            self.current = self._heading.strip()
            self._sections[self.current] = ''
            self._heading = None

    def handle_data(self, data):
        if self._skip:
            return
        if self._details and not self._in_summary and not self.open_details:
            return
        self.parts.append(data)
        if self._heading is not None:
            self._heading += data
        elif getattr(self, 'current', None) is not None:
            self._sections[self.current] += ' ' + data
        if 'figcaption' in self._in:
            self.captions[-1] += data
        if 'pre' in self._in:
            self.pre[-1] += data

    @property
    def sections(self):
        """{h2 heading: the visible text under it, whitespace normalised}."""
        return {k: ' '.join(v.split()) for k, v in self._sections.items()}

    @property
    def text(self):
        return ' '.join(' '.join(self.parts).split())


def visible(html_text, open_details=False):
    """The parsed :class:`VisibleText` of an HTML page."""
    p = VisibleText(open_details)
    p.feed(html_text)
    return p
