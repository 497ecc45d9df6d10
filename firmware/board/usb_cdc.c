/* Minimal USB CDC-ACM device on OTG_FS (see usb_cdc.h for the scope and the sources).
 *
 * Section numbers are RM0090's. The core runs in slave mode: every packet
 * goes through its FIFOs by CPU reads and writes in the OTG interrupt, which
 * runs at a lower priority than the 10 kHz control interrupt.
 */
#include "usb_cdc.h"

#include <string.h>

#include "board.h"
#include "stm32f405.h"

#define EP0_SIZE 64u    /* control endpoint packet size (bMaxPacketSize0) */
#define BULK_SIZE 64u   /* full-speed bulk maximum (USB 2.0, 5.8.3) */
#define NOTIFY_SIZE 8u  /* ACM notification endpoint */
#define EP_DATA 1u      /* bulk IN 0x81 and OUT 0x01 */
#define EP_NOTIFY 2u    /* interrupt IN 0x82 */

/* FIFO RAM (34.11): 1.25 KB = 320 words on OTG_FS. The receive FIFO needs at
 * least (5 * 1 + 8) + (64 / 4 + 1) + 2 * 2 + 1 = 35 words (34.11.1's formula for
 * one control and two OUT endpoints); 128 leaves room for back-to-back packets. */
#define RX_FIFO_WORDS 128u
#define TX0_FIFO_WORDS 16u  /* one 64-byte EP0 packet */
#define TX1_FIFO_WORDS 128u /* bulk IN */
#define TX2_FIFO_WORDS 16u  /* notification */
_Static_assert(RX_FIFO_WORDS + TX0_FIFO_WORDS + TX1_FIFO_WORDS + TX2_FIFO_WORDS <= 320u, "OTG_FS FIFO RAM is 320 words");

/* ---- descriptors (USB 2.0 9.6; CDC 1.2 5; PSTN 1.2 5.3) ---------------------------- */
static const uint8_t device_desc[18] = {
    18, 1,            /* bLength, DEVICE */
    0x00, 0x02,       /* bcdUSB 2.00 */
    0x02, 0x00, 0x00, /* class CDC; the interfaces carry subclass and protocol */
    EP0_SIZE,
    0x09, 0x12,       /* idVendor 0x1209: pid.codes */
    0x01, 0x00,       /* idProduct 0x0001: pid.codes' test PID, for development only;
                       * a product needs its own VID/PID */
    0x00, 0x01,       /* bcdDevice 1.00 */
    1, 2, 3,          /* strings: manufacturer, product, serial number */
    1,                /* one configuration */
};

#define CONFIG_TOTAL 67u
static const uint8_t config_desc[CONFIG_TOTAL] = {
    9, 2, CONFIG_TOTAL, 0, 2, 1, 0, 0x80, 50, /* 2 interfaces, value 1, bus-powered, 100 mA */
    /* interface 0: communications class, abstract control model, no AT protocol */
    9, 4, 0, 0, 1, 0x02, 0x02, 0x00, 0,
    5, 0x24, 0x00, 0x10, 0x01, /* header: CDC 1.10 */
    5, 0x24, 0x01, 0x00, 1,    /* call management: none; data on interface 1 */
    4, 0x24, 0x02, 0x02,       /* ACM: line coding and serial state requests */
    5, 0x24, 0x06, 0, 1,       /* union: control 0, data 1 */
    7, 5, 0x80 | EP_NOTIFY, 0x03, NOTIFY_SIZE, 0, 255, /* interrupt IN, 255 ms */
    /* interface 1: CDC data */
    9, 4, 1, 0, 2, 0x0A, 0, 0, 0,
    7, 5, EP_DATA, 0x02, BULK_SIZE, 0, 0,        /* bulk OUT */
    7, 5, 0x80 | EP_DATA, 0x02, BULK_SIZE, 0, 0, /* bulk IN */
};

static const uint8_t string0_desc[4] = {4, 3, 0x09, 0x04}; /* LANGID en-US */
static const char *const strings[] = {"twin", "twin wave simulator (STM32F405)"};

/* ---- state ------------------------------------------------------------------------------ */
static uint32_t setup_words[2];
static uint8_t ep0_buf[64];        /* built descriptors, OUT data stage */
static uint32_t ep0_out_len;
static const uint8_t *ep0_tx_ptr;
static uint32_t ep0_tx_left;
static bool ep0_tx_zlp;            /* a zero-length packet ends this IN transfer */
static bool expect_line_coding;    /* SET_LINE_CODING's data stage is due */
static uint8_t line_coding[7] = {0x00, 0xC2, 0x01, 0x00, 0, 0, 8}; /* 115200 8N1, ignored */
static volatile bool configured;
static volatile uint16_t control_line_state; /* DTR bit 0, RTS bit 1 */

/* Rings: one producer and one consumer each; free-running indices. */
#define TX_RING 4096u /* 80 ms of 1 kHz telemetry at ~50 bytes a frame */
#define RX_RING 1024u
_Static_assert((TX_RING & (TX_RING - 1u)) == 0 && (RX_RING & (RX_RING - 1u)) == 0, "ring sizes are powers of two");
static uint8_t tx_ring[TX_RING], rx_ring[RX_RING];
static volatile uint32_t tx_head, tx_tail, rx_head, rx_tail;
static volatile bool tx_busy, tx_need_zlp, rx_armed;

/* ---- FIFO access -------------------------------------------------------------------------- */
static void fifo_write(uint32_t ep, const uint8_t *data, uint32_t len)
{
    USB_OTG_INEP(ep)->TSIZ = (1u << OTG_TSIZ_PKTCNT_SHIFT) | len;
    USB_OTG_INEP(ep)->CTL |= OTG_EPCTL_EPENA | OTG_EPCTL_CNAK;
    for (uint32_t i = 0; i < len; i += 4) {
        uint32_t w = 0;
        memcpy(&w, data + i, len - i < 4 ? len - i : 4);
        USB_OTG_FIFO(ep) = w;
    }
}

/* Read the bcnt bytes of the packet just popped; bytes beyond max are read and dropped. */
static void fifo_read(uint8_t *dst, uint32_t bcnt, uint32_t max)
{
    for (uint32_t i = 0; i < bcnt; i += 4) {
        uint32_t w = USB_OTG_FIFO(0); /* every OUT packet comes through FIFO 0's window */
        uint32_t n = bcnt - i < 4u ? bcnt - i : 4u;
        if (i + n > max)
            n = i < max ? max - i : 0u;
        if (n)
            memcpy(dst + i, &w, n);
    }
}

static void flush_fifos(void)
{
    USB_OTG_GLOBAL->GRSTCTL = OTG_GRSTCTL_TXFFLSH | OTG_GRSTCTL_TXFNUM_ALL;
    while (USB_OTG_GLOBAL->GRSTCTL & OTG_GRSTCTL_TXFFLSH)
        ;
    USB_OTG_GLOBAL->GRSTCTL = OTG_GRSTCTL_RXFFLSH;
    while (USB_OTG_GLOBAL->GRSTCTL & OTG_GRSTCTL_RXFFLSH)
        ;
}

/* ---- endpoint 0 ------------------------------------------------------------------------------- */
static void ep0_arm_out(void)
{
    /* Up to three back-to-back SETUPs (34.17.5) and one data or status packet. */
    USB_OTG_OUTEP(0)->TSIZ = (3u << OTG_TSIZ_STUPCNT_SHIFT) | (1u << OTG_TSIZ_PKTCNT_SHIFT) | EP0_SIZE;
    USB_OTG_OUTEP(0)->CTL |= OTG_EPCTL_EPENA | OTG_EPCTL_CNAK;
}

static void ep0_send_next(void)
{
    uint32_t n = ep0_tx_left < EP0_SIZE ? ep0_tx_left : EP0_SIZE;
    fifo_write(0, ep0_tx_ptr, n);
    ep0_tx_ptr += n;
    ep0_tx_left -= n;
}

/* Start the data IN stage (len may be 0: the status stage of a no-data request). */
static void ep0_send(const uint8_t *data, uint32_t len, uint32_t w_length)
{
    if (len > w_length)
        len = w_length;
    ep0_tx_ptr = data;
    ep0_tx_left = len;
    /* A transfer shorter than the host asked for ends with a short packet; if it
     * fills its last packet exactly, a zero-length one must follow (USB 2.0 5.5.3). */
    ep0_tx_zlp = len < w_length && len > 0 && len % EP0_SIZE == 0;
    ep0_send_next();
}

static void ep0_status_in(void)
{
    ep0_send(NULL, 0, 0);
}

static void ep0_stall(void)
{
    USB_OTG_INEP(0)->CTL |= OTG_EPCTL_STALL;
    USB_OTG_OUTEP(0)->CTL |= OTG_EPCTL_STALL; /* the core clears both on the next SETUP */
}

static uint32_t string_desc(uint8_t index, uint8_t *out)
{
    char serial[25];
    const char *s;
    if (index == 3) {
        /* The chip's 96-bit unique ID as 24 hex digits: a stable, distinct serial. */
        static const char hex[] = "0123456789ABCDEF";
        const uint8_t *uid = (const uint8_t *)UID_BASE;
        for (int i = 0; i < 12; i++) {
            serial[2 * i] = hex[uid[i] >> 4];
            serial[2 * i + 1] = hex[uid[i] & 15u];
        }
        serial[24] = '\0';
        s = serial;
    } else {
        s = strings[index - 1];
    }
    uint32_t n = 0;
    while (s[n] && 2u + 2u * (n + 1u) <= sizeof ep0_buf) {
        out[2 + 2 * n] = (uint8_t)s[n]; /* UTF-16LE, ASCII only */
        out[3 + 2 * n] = 0;
        n++;
    }
    out[0] = (uint8_t)(2 + 2 * n);
    out[1] = 3;
    return out[0];
}

static void configure_endpoints(void)
{
    USB_OTG_INEP(EP_DATA)->CTL = OTG_EPCTL_USBAEP | (2u << OTG_EPCTL_EPTYP_SHIFT) | (EP_DATA << OTG_EPCTL_TXFNUM_SHIFT) |
                                 BULK_SIZE | OTG_EPCTL_SD0PID | OTG_EPCTL_SNAK;
    USB_OTG_INEP(EP_NOTIFY)->CTL = OTG_EPCTL_USBAEP | (3u << OTG_EPCTL_EPTYP_SHIFT) |
                                   (EP_NOTIFY << OTG_EPCTL_TXFNUM_SHIFT) | NOTIFY_SIZE | OTG_EPCTL_SD0PID | OTG_EPCTL_SNAK;
    USB_OTG_OUTEP(EP_DATA)->CTL = OTG_EPCTL_USBAEP | (2u << OTG_EPCTL_EPTYP_SHIFT) | BULK_SIZE | OTG_EPCTL_SD0PID;
    USB_OTG_DEVICE->DAINTMSK |= (1u << EP_DATA) | (1u << (16u + EP_DATA));
    tx_busy = false;
    tx_need_zlp = false;
    rx_armed = false;
    configured = true;
}

/* A new SETUP aborts an unfinished IN transfer on EP0 (the host gave up on it):
 * disable the endpoint and empty its FIFO before anything new is written. */
static void ep0_abort_in(void)
{
    if (!(USB_OTG_INEP(0)->CTL & OTG_EPCTL_EPENA))
        return;
    USB_OTG_INEP(0)->CTL |= OTG_EPCTL_EPDIS | OTG_EPCTL_SNAK;
    for (uint32_t i = 0; i < 100000u && (USB_OTG_INEP(0)->CTL & OTG_EPCTL_EPENA); i++)
        ;
    USB_OTG_GLOBAL->GRSTCTL = OTG_GRSTCTL_TXFFLSH; /* TXFNUM 0: EP0's FIFO */
    for (uint32_t i = 0; i < 100000u && (USB_OTG_GLOBAL->GRSTCTL & OTG_GRSTCTL_TXFFLSH); i++)
        ;
}

static void handle_setup(void)
{
    ep0_abort_in();
    uint8_t bm = (uint8_t)setup_words[0], req = (uint8_t)(setup_words[0] >> 8);
    uint16_t w_value = (uint16_t)(setup_words[0] >> 16);
    uint16_t w_length = (uint16_t)(setup_words[1] >> 16);
    ep0_tx_left = 0;
    ep0_tx_zlp = false;
    expect_line_coding = false;
    if ((bm & 0x60u) == 0x00u) { /* standard request (USB 2.0 9.4) */
        switch (req) {
        case 0: /* GET_STATUS: not self-powered, no remote wakeup, not halted */
            ep0_buf[0] = ep0_buf[1] = 0;
            ep0_send(ep0_buf, 2, w_length);
            break;
        case 1: /* CLEAR_FEATURE */
        case 3: /* SET_FEATURE */
        case 11: /* SET_INTERFACE: one alternate setting each */
            ep0_status_in();
            break;
        case 5: /* SET_ADDRESS: the core answers with the new address after the status stage */
            USB_OTG_DEVICE->DCFG = (USB_OTG_DEVICE->DCFG & ~(0x7Fu << OTG_DCFG_DAD_SHIFT)) |
                                   ((uint32_t)(w_value & 0x7Fu) << OTG_DCFG_DAD_SHIFT);
            ep0_status_in();
            break;
        case 6: { /* GET_DESCRIPTOR */
            uint8_t type = (uint8_t)(w_value >> 8), index = (uint8_t)w_value;
            if (type == 1)
                ep0_send(device_desc, sizeof device_desc, w_length);
            else if (type == 2)
                ep0_send(config_desc, sizeof config_desc, w_length);
            else if (type == 3 && index == 0)
                ep0_send(string0_desc, sizeof string0_desc, w_length);
            else if (type == 3 && index <= 3)
                ep0_send(ep0_buf, string_desc(index, ep0_buf), w_length);
            else
                ep0_stall(); /* device qualifier (6) and others: a full-speed-only device stalls */
            break;
        }
        case 8: /* GET_CONFIGURATION */
            ep0_buf[0] = configured ? 1u : 0u;
            ep0_send(ep0_buf, 1, w_length);
            break;
        case 9: /* SET_CONFIGURATION */
            if (w_value == 1u)
                configure_endpoints();
            else
                configured = false;
            ep0_status_in();
            break;
        case 10: /* GET_INTERFACE */
            ep0_buf[0] = 0;
            ep0_send(ep0_buf, 1, w_length);
            break;
        default:
            ep0_stall();
        }
    } else if ((bm & 0x60u) == 0x20u) { /* class request to the interface (PSTN 1.2 6.3) */
        switch (req) {
        case 0x20: /* SET_LINE_CODING: 7 bytes follow in the data OUT stage */
            expect_line_coding = true;
            break;
        case 0x21: /* GET_LINE_CODING */
            ep0_send(line_coding, sizeof line_coding, w_length);
            break;
        case 0x22: /* SET_CONTROL_LINE_STATE */
            control_line_state = w_value;
            ep0_status_in();
            break;
        case 0x23: /* SEND_BREAK */
            ep0_status_in();
            break;
        default:
            ep0_stall();
        }
    } else {
        ep0_stall();
    }
    ep0_arm_out();
}

/* ---- bulk data ---------------------------------------------------------------------------------- */
static void rx_arm_if_room(void)
{
    if (!configured || rx_armed || RX_RING - (rx_head - rx_tail) < BULK_SIZE)
        return; /* no room for a whole packet: leave the endpoint NAKing (flow control) */
    rx_armed = true;
    USB_OTG_OUTEP(EP_DATA)->TSIZ = (1u << OTG_TSIZ_PKTCNT_SHIFT) | BULK_SIZE;
    USB_OTG_OUTEP(EP_DATA)->CTL |= OTG_EPCTL_EPENA | OTG_EPCTL_CNAK;
}

static void tx_kick(void)
{
    if (!configured || tx_busy)
        return;
    uint32_t n = tx_head - tx_tail;
    if (n == 0) {
        if (tx_need_zlp) { /* a transfer that filled its last packet ends with a ZLP */
            tx_need_zlp = false;
            tx_busy = true;
            fifo_write(EP_DATA, NULL, 0);
        }
        return;
    }
    uint8_t pkt[BULK_SIZE];
    if (n > BULK_SIZE)
        n = BULK_SIZE;
    for (uint32_t i = 0; i < n; i++)
        pkt[i] = tx_ring[(tx_tail + i) & (TX_RING - 1u)];
    tx_tail += n;
    tx_need_zlp = n == BULK_SIZE;
    tx_busy = true;
    fifo_write(EP_DATA, pkt, n);
}

/* ---- interrupt -------------------------------------------------------------------------------------- */
static void usb_reset(void)
{
    /* 34.17.5, endpoint initialization on USB reset. */
    for (uint32_t ep = 0; ep < 4; ep++)
        USB_OTG_OUTEP(ep)->CTL |= OTG_EPCTL_SNAK;
    flush_fifos();
    USB_OTG_DEVICE->DAINTMSK = (1u << 0) | (1u << 16);
    USB_OTG_DEVICE->DOEPMSK = OTG_DOEPINT_STUP | OTG_EPINT_XFRC;
    USB_OTG_DEVICE->DIEPMSK = OTG_EPINT_XFRC;
    USB_OTG_DEVICE->DCFG &= ~(0x7Fu << OTG_DCFG_DAD_SHIFT);
    configured = false;
    tx_busy = false;
    rx_armed = false;
    ep0_arm_out();
}

void OTG_FS_IRQHandler(void)
{
    uint32_t sts = USB_OTG_GLOBAL->GINTSTS & USB_OTG_GLOBAL->GINTMSK;
    if (sts & OTG_GINT_USBRST) {
        USB_OTG_GLOBAL->GINTSTS = OTG_GINT_USBRST;
        usb_reset();
    }
    if (sts & OTG_GINT_ENUMDNE) {
        USB_OTG_GLOBAL->GINTSTS = OTG_GINT_ENUMDNE;
        USB_OTG_INEP(0)->CTL &= ~3u; /* MPSIZ code 0: 64-byte EP0 packets (34.17.5, enumeration done) */
        USB_OTG_DEVICE->DCTL |= OTG_DCTL_CGINAK;
    }
    if (sts & (OTG_GINT_USBSUSP | OTG_GINT_WKUPINT))
        USB_OTG_GLOBAL->GINTSTS = sts & (OTG_GINT_USBSUSP | OTG_GINT_WKUPINT);
    while (USB_OTG_GLOBAL->GINTSTS & OTG_GINT_RXFLVL) {
        uint32_t st = USB_OTG_GLOBAL->GRXSTSP;
        uint32_t ep = st & OTG_RXSTS_EPNUM_MASK;
        uint32_t bcnt = (st >> OTG_RXSTS_BCNT_SHIFT) & OTG_RXSTS_BCNT_MASK;
        uint32_t pktsts = (st >> OTG_RXSTS_PKTSTS_SHIFT) & OTG_RXSTS_PKTSTS_MASK;
        if (pktsts == OTG_PKTSTS_SETUP_DATA) {
            fifo_read((uint8_t *)setup_words, bcnt, sizeof setup_words);
        } else if (pktsts == OTG_PKTSTS_OUT_DATA && ep == 0) {
            fifo_read(ep0_buf, bcnt, sizeof ep0_buf);
            ep0_out_len = bcnt;
        } else if (pktsts == OTG_PKTSTS_OUT_DATA && ep == EP_DATA) {
            uint8_t pkt[BULK_SIZE];
            fifo_read(pkt, bcnt, sizeof pkt);
            for (uint32_t i = 0; i < bcnt && i < BULK_SIZE; i++) /* room was checked when armed */
                rx_ring[(rx_head + i) & (RX_RING - 1u)] = pkt[i];
            rx_head += bcnt < BULK_SIZE ? bcnt : BULK_SIZE;
        }
        /* other statuses (transfer or setup complete, global NAK) carry no data */
    }
    if (sts & OTG_GINT_OEPINT) {
        uint32_t daint = USB_OTG_DEVICE->DAINT & USB_OTG_DEVICE->DAINTMSK;
        if (daint & (1u << 16)) {
            uint32_t i = USB_OTG_OUTEP(0)->INT;
            USB_OTG_OUTEP(0)->INT = i;
            if (i & OTG_EPINT_XFRC) {
                if (expect_line_coding && ep0_out_len >= sizeof line_coding) {
                    memcpy(line_coding, ep0_buf, sizeof line_coding);
                    expect_line_coding = false;
                    ep0_status_in();
                }
                ep0_arm_out();
            }
            if (i & OTG_DOEPINT_STUP)
                handle_setup();
        }
        if (daint & (1u << (16u + EP_DATA))) {
            uint32_t i = USB_OTG_OUTEP(EP_DATA)->INT;
            USB_OTG_OUTEP(EP_DATA)->INT = i;
            if (i & OTG_EPINT_XFRC)
                rx_armed = false;
        }
    }
    if (sts & OTG_GINT_IEPINT) {
        uint32_t daint = USB_OTG_DEVICE->DAINT & USB_OTG_DEVICE->DAINTMSK;
        if (daint & 1u) {
            uint32_t i = USB_OTG_INEP(0)->INT;
            USB_OTG_INEP(0)->INT = i;
            if (i & OTG_EPINT_XFRC) {
                if (ep0_tx_left > 0) {
                    ep0_send_next();
                } else if (ep0_tx_zlp) {
                    ep0_tx_zlp = false;
                    fifo_write(0, NULL, 0);
                }
            }
        }
        if (daint & (1u << EP_DATA)) {
            uint32_t i = USB_OTG_INEP(EP_DATA)->INT;
            USB_OTG_INEP(EP_DATA)->INT = i;
            if (i & OTG_EPINT_XFRC)
                tx_busy = false;
        }
    }
    /* Also reached when the main loop pends this interrupt after queueing data
     * or freeing receive room. */
    tx_kick();
    rx_arm_if_room();
}

/* ---- main-loop side -------------------------------------------------------------------------------- */
void usb_cdc_init(void)
{
    RCC->AHB1ENR |= RCC_AHB1ENR_GPIOAEN;
    RCC->AHB2ENR |= RCC_AHB2ENR_OTGFSEN;
    (void)RCC->AHB2ENR; /* read back: the clock is on before the first register access */
    /* PA11 = OTG_FS_DM, PA12 = OTG_FS_DP: alternate function 10 (datasheet DS8626, Table 9). */
    GPIOA->MODER = (GPIOA->MODER & ~(0xFu << 22)) | (0xAu << 22);
    GPIOA->OSPEEDR |= 0xFu << 22;
    GPIOA->AFR[1] = (GPIOA->AFR[1] & ~(0xFFu << 12)) | (0xAAu << 12);

    while (!(USB_OTG_GLOBAL->GRSTCTL & OTG_GRSTCTL_AHBIDL))
        ;
    USB_OTG_GLOBAL->GRSTCTL = OTG_GRSTCTL_CSRST; /* core soft reset */
    while (USB_OTG_GLOBAL->GRSTCTL & OTG_GRSTCTL_CSRST)
        ;
    while (!(USB_OTG_GLOBAL->GRSTCTL & OTG_GRSTCTL_AHBIDL))
        ;
    /* Device mode forced; PHYSEL (bit 6) the internal full-speed PHY; turnaround
     * time 6 for an AHB clock above 32 MHz (34.16.2, GUSBCFG TRDT). */
    USB_OTG_GLOBAL->GUSBCFG = OTG_GUSBCFG_FDMOD | (1u << 6) | (6u << OTG_GUSBCFG_TRDT_SHIFT);
    board_delay_us(25000); /* 34.16.2: at least 25 ms for the forced mode to take effect */
    /* Transceiver on; VBUS sensing off (assumption: PA9 is not wired to VBUS on
     * this board, so the pull-up must not wait for it). */
    USB_OTG_GLOBAL->GCCFG = OTG_GCCFG_PWRDWN | OTG_GCCFG_NOVBUSSENS;
    USB_OTG_PCGCCTL = 0; /* PHY clock not gated */
    USB_OTG_DEVICE->DCFG = OTG_DCFG_DSPD_FS;

    USB_OTG_GLOBAL->GRXFSIZ = RX_FIFO_WORDS;
    USB_OTG_GLOBAL->DIEPTXF0 = (TX0_FIFO_WORDS << 16) | RX_FIFO_WORDS;
    USB_OTG_GLOBAL->DIEPTXF[0] = (TX1_FIFO_WORDS << 16) | (RX_FIFO_WORDS + TX0_FIFO_WORDS);
    USB_OTG_GLOBAL->DIEPTXF[1] = (TX2_FIFO_WORDS << 16) | (RX_FIFO_WORDS + TX0_FIFO_WORDS + TX1_FIFO_WORDS);
    flush_fifos();

    USB_OTG_DEVICE->DIEPMSK = OTG_EPINT_XFRC;
    USB_OTG_DEVICE->DOEPMSK = OTG_DOEPINT_STUP | OTG_EPINT_XFRC;
    USB_OTG_DEVICE->DAINTMSK = (1u << 0) | (1u << 16);
    USB_OTG_GLOBAL->GINTSTS = 0xFFFFFFFFu;
    USB_OTG_GLOBAL->GINTMSK = OTG_GINT_USBRST | OTG_GINT_ENUMDNE | OTG_GINT_RXFLVL | OTG_GINT_IEPINT | OTG_GINT_OEPINT |
                              OTG_GINT_USBSUSP | OTG_GINT_WKUPINT;
    USB_OTG_GLOBAL->GAHBCFG = OTG_GAHBCFG_GINTMSK;
    nvic_enable(OTG_FS_IRQn, BOARD_USB_IRQ_PRIORITY);
    USB_OTG_DEVICE->DCTL = 0; /* SDIS clear: pull up DP, the host sees the device */
}

bool usb_cdc_configured(void)
{
    return configured;
}

size_t usb_cdc_write_room(void)
{
    return TX_RING - (tx_head - tx_tail);
}

bool usb_cdc_write(const uint8_t *data, size_t len)
{
    if (!configured || len > usb_cdc_write_room())
        return false;
    uint32_t h = tx_head;
    for (size_t i = 0; i < len; i++)
        tx_ring[(h + i) & (TX_RING - 1u)] = data[i];
    __asm__ volatile("dmb" ::: "memory"); /* the bytes are in the ring before the index says so */
    tx_head = h + (uint32_t)len;
    nvic_set_pending(OTG_FS_IRQn); /* the interrupt starts the transfer if the endpoint is idle */
    return true;
}

size_t usb_cdc_read(uint8_t *data, size_t max)
{
    uint32_t t = rx_tail, n = rx_head - t;
    if (n > max)
        n = (uint32_t)max;
    for (uint32_t i = 0; i < n; i++)
        data[i] = rx_ring[(t + i) & (RX_RING - 1u)];
    __asm__ volatile("dmb" ::: "memory");
    rx_tail = t + n;
    if (n && !rx_armed)
        nvic_set_pending(OTG_FS_IRQn); /* room again: let the interrupt re-arm OUT */
    return n;
}
